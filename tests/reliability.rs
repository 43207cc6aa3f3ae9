//! Reliability and access: the real `felis serve` under hostile input, faults, signals
//! and access rules (issue "Reliability and security of the server").
mod common;
use common::*;
use serde_json::json;
use std::process::Command;
use std::time::Duration;

const TOKEN: &str = "test-token-0123456789";

fn with_auth(method: &str, url: &str, auth: Option<&str>) -> ureq::Request {
    let r = ureq::request(method, url).timeout(Duration::from_secs(10));
    // Requests that change state are JSON (else 415, after the token check).
    let r = if method == "GET" {
        r
    } else {
        r.set("Content-Type", "application/json")
    };
    match auth {
        Some(a) => r.set("Authorization", a),
        None => r,
    }
}

fn status(res: Result<ureq::Response, ureq::Error>) -> (u16, Option<ureq::Response>) {
    match res {
        Ok(r) => (r.status(), Some(r)),
        Err(ureq::Error::Status(s, r)) => (s, Some(r)),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn a_token_guards_mutations_and_the_stream() {
    let srv = Server::start(&["--rerun-port", "0", "--token", TOKEN]);
    let url = |p: &str| format!("{}{p}", srv.base);
    // Reading is open; the dashboard learns that a token is needed.
    assert_eq!(srv.get("/api/info")["token_required"], true);
    srv.get("/api/state");
    let body = r#"{"psi": 0.3}"#;
    for auth in [
        None,
        Some("Bearer wrong-token-0123456789"),
        Some(TOKEN),
        Some("Basic x"),
    ] {
        let (code, r) = status(with_auth("PUT", &url("/api/psi"), auth).send_string(body));
        assert_eq!(code, 401, "{auth:?}");
        let r = r.unwrap();
        assert_eq!(r.header("WWW-Authenticate"), Some("Bearer"));
        let v: serde_json::Value = serde_json::from_str(&r.into_string().unwrap()).unwrap();
        assert_eq!(v["field"], "Authorization", "{v}");
    }
    let bearer = format!("Bearer {TOKEN}");
    let (code, _) = status(with_auth("PUT", &url("/api/psi"), Some(&bearer)).send_string(body));
    assert_eq!(code, 200);
    assert_eq!(srv.get("/api/state")["psi"], 0.3);
    // Every operation of the OpenAPI document but the plain reads is guarded: a missing
    // and a wrong token are refused (and the document says so); reads stay open.
    let doc = srv.get("/api/openapi.json");
    let mut guarded = 0;
    for (path, ops) in doc["paths"].as_object().unwrap() {
        let url = url(&path.replace("{name}", "nosuch"));
        for (method, op) in ops.as_object().unwrap() {
            let m = method.to_uppercase();
            let send = |auth: Option<&str>| {
                let r = with_auth(&m, &url, auth);
                status(if m == "GET" {
                    r.call()
                } else {
                    r.send_string("{}")
                })
                .0
            };
            if m == "GET" && path != "/api/stream" {
                assert_ne!(send(None), 401, "{m} {path} is a read");
                continue;
            }
            guarded += 1;
            for auth in [None, Some("Bearer wrong-token-0123456789")] {
                assert_eq!(send(auth), 401, "{m} {path} with {auth:?}");
            }
            assert!(
                op["responses"].get("401").is_some(),
                "{m} {path}: 401 undocumented"
            );
        }
    }
    assert!(guarded >= 10, "{guarded} guarded operations");
    // Unknown routes too (nothing to probe without the token).
    let (code, _) = status(with_auth("POST", &url("/api/nonesuch"), None).send_string("{}"));
    assert_eq!(code, 401);
    // The stream: header or, for EventSource, the query parameter.
    let (code, _) = status(with_auth("GET", &url("/api/stream"), None).call());
    assert_eq!(code, 401);
    let (code, _) = status(with_auth("GET", &url("/api/stream?access_token=nope"), None).call());
    assert_eq!(code, 401);
    let (code, r) = status(
        with_auth(
            "GET",
            &url(&format!("/api/stream?access_token={TOKEN}")),
            None,
        )
        .call(),
    );
    assert_eq!(code, 200);
    let mut first = [0u8; 64];
    std::io::Read::read(&mut r.unwrap().into_reader(), &mut first).unwrap();
    assert!(String::from_utf8_lossy(&first).contains("event:"));
}

/// A token with `+`, `/` and `=` reaches the stream percent-encoded, as the dashboard's
/// encodeURIComponent sends it (on main such a stream was refused with 401).
#[test]
fn a_percent_encoded_query_token_opens_the_stream() {
    let token = "felis+token/with=signs01";
    let srv = Server::start(&["--rerun-port", "0", "--token", token]);
    let url = |p: &str| format!("{}{p}", srv.base);
    let (code, r) = status(
        with_auth(
            "GET",
            &url("/api/stream?access_token=felis%2Btoken%2Fwith%3Dsigns01"),
            None,
        )
        .call(),
    );
    assert_eq!(code, 200);
    drop(r);
    let (code, _) = status(
        with_auth(
            "GET",
            &url("/api/stream?access_token=felis%2Btoken%2Fwith%3Dsigns02"),
            None,
        )
        .call(),
    );
    assert_eq!(code, 401);
}

#[test]
fn binding_off_loopback_needs_a_long_enough_token() {
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_felis"))
            .args(["serve", "--rerun-port", "0"])
            .args(args)
            .env_remove("FELIS_TOKEN")
            .output()
            .unwrap()
    };
    let out = run(&["--bind", "0.0.0.0:0"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not loopback") && err.contains("--token"),
        "{err}"
    );
    let out = run(&["--bind", "127.0.0.1:0", "--token", "short"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least 16"));
}

/// A printing command whose reader has hung up (`felis params | true`) ends by SIGPIPE,
/// as any Unix tool does, not with a panic in println!.
#[test]
fn a_closed_pipe_ends_a_printing_command_quietly() {
    use std::os::unix::process::ExitStatusExt;
    // The read end is closed before the command starts: its first write finds no reader.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_felis"))
        .args(["params", "--params", "tuned"])
        .stdout(writer)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{:?}", out.status);
}

#[test]
fn a_recording_folder_that_cannot_take_it_is_a_clear_error_and_the_loop_goes_on() {
    let dir = temp_dir("storage");
    // A regular file where the folder should be: nothing can be created in it (even by
    // root, unlike a read-only folder).
    let not_a_dir = dir.join("file");
    std::fs::write(&not_a_dir, b"x").unwrap();
    let srv = Server::start(&[
        "--rate",
        "max",
        "--rerun-port",
        "0",
        "--recordings-dir",
        not_a_dir.to_str().unwrap(),
    ]);
    let (code, v) = srv.call("POST", "/api/recordings", Some(r#"{"name": "r1"}"#));
    assert_eq!(code, 507, "{v}");
    assert!(
        v["error"].as_str().unwrap().contains("cannot record"),
        "{v}"
    );
    let t = srv.get("/api/state")["t"].as_f64().unwrap();
    srv.wait_sim(t + 1.0);
    assert_eq!(srv.get("/api/state")["recording"], serde_json::Value::Null);
    drop(srv);
    // Too little free space (a threshold no disk meets).
    let srv = Server::start(&[
        "--rerun-port",
        "0",
        "--recordings-dir",
        dir.join("rec").to_str().unwrap(),
        "--min-free-mb",
        "1000000000",
    ]);
    let (code, v) = srv.call("POST", "/api/recordings", Some(r#"{"name": "r2"}"#));
    assert_eq!(code, 507, "{v}");
    assert!(v["error"].as_str().unwrap().contains("MB free"), "{v}");
}

#[test]
fn bodies_are_size_limited() {
    let srv = Server::start(&["--rerun-port", "0"]);
    let big = format!(r#"{{"name": "{}"}}"#, "a".repeat(300 * 1024));
    let (code, v) = srv.call("POST", "/api/recordings", Some(&big));
    assert_eq!(code, 413, "{v}");
    // Names never leave the recordings folder, however spelled.
    for name in [
        "../x",
        "/abs",
        "a/b",
        "..",
        "nul\u{0}",
        "\u{e9}t\u{e9}",
        &"n".repeat(65),
    ] {
        let body = json!({ "name": name }).to_string();
        let (code, v) = srv.call("POST", "/api/recordings", Some(&body));
        assert_eq!(
            (code, v["field"].as_str()),
            (422, Some("name")),
            "{name:?}: {v}"
        );
    }
}

#[test]
fn the_strongest_push_gives_a_reported_fall_and_reset_walks_again() {
    let srv = Server::start(&["--rate", "max", "--rerun-port", "0", "--psi", "0.25"]);
    srv.wait_sim(2.0);
    // The strongest accepted pushes, down on the pelvis, until the model falls.
    let mut fallen = None;
    for _ in 0..20 {
        srv.ok(
            "POST",
            "/api/perturb",
            json!({"body": "pelvis", "impulse": [-2.0, -2.0]}),
        );
        srv.ok(
            "POST",
            "/api/perturb",
            json!({"body": "spine", "force": [0.0, -50.0], "duration_s": 0.5}),
        );
        // Until it falls (then time stops) or 0.6 s have passed.
        let t = srv.get("/api/state")["t"].as_f64().unwrap();
        let s = loop {
            let s = srv.get("/api/state");
            if s["fallen"] == true || s["t"].as_f64().unwrap() >= t + 0.6 {
                break s;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        if s["fallen"] == true {
            fallen = Some(s);
            break;
        }
    }
    let s = fallen.expect("the strongest pushes never made the model fall");
    let reason = s["status"]["reason"].as_str().unwrap();
    // Pressed down, the model may also crouch on both feet and stop stepping: a stall, a
    // reported end of the run like a fall.
    assert!(["hip_too_low", "pitch", "stalled"].contains(&reason), "{s}");
    assert_eq!(s["status"]["state"], "fallen");
    // The state is frozen and finite (serde_json writes a NaN as null: no number of the
    // body may be null); reset brings back a walking model.
    let s = srv.get("/api/state");
    fn finite(v: &serde_json::Value) -> bool {
        match v {
            serde_json::Value::Null => false,
            serde_json::Value::Array(a) => a.iter().all(finite),
            serde_json::Value::Object(m) => m.values().all(finite),
            _ => true,
        }
    }
    for key in [
        "t",
        "psi",
        "support_x",
        "support_speed",
        "legs",
        "figure",
        "status",
    ] {
        assert!(finite(&s[key]), "{key}: {}", s[key]);
    }
    srv.ok("POST", "/api/reset", json!({}));
    // Past the metrics' 5 s warm-up, with steps after it.
    let s = srv.wait_sim(9.0);
    assert_eq!(s["fallen"], false, "{s}");
    assert!(srv.speed_over(2.0) > 0.2);
    let m = srv.get("/api/metrics");
    assert!(m["legs"]["left"]["steps"].as_u64().unwrap() >= 3, "{m}");
}

fn signal_while_recording_leaves_a_valid_file(signal: &str) {
    let dir = temp_dir(&format!("signal-{signal}"));
    let mut srv = Server::start(&[
        "--rate",
        "2",
        "--rerun-port",
        "0",
        "--record",
        "killed",
        "--recordings-dir",
        dir.to_str().unwrap(),
    ]);
    srv.wait_sim(2.0);
    Command::new("kill")
        .args([&format!("-{signal}"), &srv.child.id().to_string()])
        .status()
        .unwrap();
    let status = srv.child.wait().unwrap();
    assert!(
        status.success(),
        "felis serve exited with {status} on SIG{signal}"
    );
    verify(&dir.join("killed.rrd"));
}

#[test]
fn sigint_while_recording_leaves_a_valid_file() {
    signal_while_recording_leaves_a_valid_file("INT");
}

/// Schemathesis (PyPI, installed by .ci/run) against the served OpenAPI document of a
/// server started with `args`, seeded with `seed`, sending `headers`: generated valid and
/// invalid requests for every operation; no 5xx, every response as documented, invalid
/// input refused, valid input accepted (with one documented exception,
/// tests/schemathesis.toml).
fn fuzz(args: &[&str], headers: &[String], seed: u32) {
    let dir = temp_dir(&format!("fuzz-{seed}"));
    let rec = dir.join("rec");
    let mut all = vec![
        "--rerun-port",
        "0",
        "--recordings-dir",
        rec.to_str().unwrap(),
        "--access-log",
    ];
    all.extend(args);
    let log = dir.join("stderr.txt");
    let srv = Server::start_logging(&all, &log);
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/schemathesis.toml");
    let out = Command::new("schemathesis")
        .args(["--no-color", "--config-file", config, "run"])
        .arg(format!("{}/api/openapi.json", srv.base))
        // A fixed number of cases, no time budget: the run must not depend on the load
        // (tests/schemathesis.toml).
        .args(["--max-examples", "50", "--seed", &seed.to_string()])
        .args(headers.iter().flat_map(|h| ["-H", h.as_str()]))
        .current_dir(&dir)
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "schemathesis not found ({e}): `pip install schemathesis==4.32.5` (.ci/run does)"
            )
        });
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "schemathesis (seed {seed}) found problems:\n{text}"
    );
    assert!(text.contains("No issues found"), "{text}");
    // The server is still fine after the barrage, and the barrage reached the handlers:
    // state changes were accepted (with a token, only if it was sent).
    assert_eq!(srv.get("/healthz")["ok"], true);
    let said = std::fs::read_to_string(&log).unwrap();
    let accepted = said
        .lines()
        .filter(|l| l.contains("PUT /api/psi 200") || l.contains("POST /api/perturb 200"))
        .count();
    assert!(
        accepted >= 10,
        "{accepted} state changes accepted (seed {seed})"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn api_fuzz_conforms_to_its_openapi_document() {
    for seed in [1, 2] {
        fuzz(&[], &[], seed);
    }
}

/// The same with a token: every state change then passes the token check and reaches the
/// handlers' own validation, which the tokenless runs test only where no token is needed.
#[test]
fn api_fuzz_with_the_token_conforms_to_its_openapi_document() {
    for seed in [3, 4] {
        fuzz(
            &["--token", TOKEN],
            &[format!("Authorization: Bearer {TOKEN}")],
            seed,
        );
    }
}

/// A small tmpfs, mounted for one test and unmounted when it ends.
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(tag: &str, size: &str) -> Self {
        let dir = temp_dir(tag);
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .output()
            .expect("mount");
        assert!(
            out.status.success(),
            "mounting a tmpfs needs root (CI runs as root): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Tmpfs(dir)
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The state once the server has stopped its recording by itself (within `secs`).
fn wait_recording_stopped(srv: &Server, secs: u64) -> serde_json::Value {
    let deadline = std::time::Instant::now() + Duration::from_secs(secs);
    loop {
        let s = srv.get("/api/state");
        if !s["recording_stopped"].is_null() {
            return s;
        }
        assert!(std::time::Instant::now() < deadline, "still recording: {s}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_filling_disk_stops_the_recording_whole_and_the_loop_goes_on() {
    // 20 MB of disk; a recording needs 8 MB free to start and stops below 4 MB.
    let disk = Tmpfs::mount("tmpfs", "20m");
    let srv = Server::start(&[
        "--rate",
        "max",
        "--rerun-port",
        "0",
        "--min-free-mb",
        "8",
        "--recordings-dir",
        disk.0.to_str().unwrap(),
    ]);
    let events = collect_events(&srv.base);
    srv.ok("POST", "/api/recordings", json!({"name": "fill"}));
    let s = wait_recording_stopped(&srv, 120);
    let stopped = &s["recording_stopped"];
    assert_eq!(stopped["name"], "fill");
    assert!(
        stopped["reason"].as_str().unwrap().contains("nearly full"),
        "{stopped}"
    );
    assert!(s["recording"].is_null(), "{s}");
    // The loop goes on, and the stream told its clients.
    srv.wait_sim(s["t"].as_f64().unwrap() + 2.0);
    std::thread::sleep(Duration::from_millis(300));
    let seen = events.lock().unwrap().clone();
    assert!(
        seen.iter()
            .any(|e| e["kind"] == "recording_stopped" && e["name"] == "fill"),
        "no recording_stopped among {} events",
        seen.len()
    );
    // The file holds what was recorded, whole, and it is in the list.
    let path = disk.0.join("fill.rrd");
    let bytes = std::fs::metadata(&path).unwrap().len();
    assert!(bytes > 8 << 20, "{bytes} bytes");
    verify(&path);
    // What it holds exports, outside the full disk; the list says why it stopped.
    assert!(export_rows(&path, "fill-export") > 100);
    let listed = &srv.get("/api/recordings")["recordings"][0];
    assert_eq!(listed["name"], "fill");
    assert_eq!(listed["stopped"], stopped["reason"], "{listed}");
    // The file says so itself, in its properties.
    let (_, printed) = rerun_cli(&["rrd", "print", path.to_str().unwrap()]);
    assert!(
        printed.contains("/__properties/stopped"),
        "no stopped property in {}",
        &printed[..printed.len().min(2000)]
    );
    // With too little space left, a new one is refused up front.
    let (code, v) = srv.call("POST", "/api/recordings", Some(r#"{"name": "more"}"#));
    assert_eq!(code, 507, "{v}");
}

/// `felis export` of `rrd` into a CSV outside its folder: the table's line count.
fn export_rows(rrd: &std::path::Path, tag: &str) -> usize {
    let out = temp_dir(tag).join("export.csv");
    let export = Command::new(env!("CARGO_BIN_EXE_felis"))
        .arg("export")
        .arg(rrd)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        export.status.success(),
        "felis export {}: {}",
        rrd.display(),
        String::from_utf8_lossy(&export.stderr)
    );
    std::fs::read_to_string(&out).unwrap().lines().count()
}

#[test]
fn a_disk_filled_by_another_process_stops_the_recording_with_its_write_error() {
    // No reserve (--min-free-mb 0): only the failed write can stop this recording.
    let disk = Tmpfs::mount("tmpfs-filled", "16m");
    let stderr = temp_dir("filled-stderr").join("stderr.txt");
    let srv = Server::start_logging(
        &[
            "--rate",
            "max",
            "--rerun-port",
            "0",
            "--min-free-mb",
            "0",
            "--recordings-dir",
            disk.0.to_str().unwrap(),
        ],
        &stderr,
    );
    srv.ok("POST", "/api/recordings", json!({"name": "cut"}));
    // Some of it on disk (the file sink writes every half second)...
    let file = disk.0.join("cut.rrd");
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while std::fs::metadata(&file).map_or(0, |m| m.len()) < 2 << 20 {
        assert!(std::time::Instant::now() < deadline, "nothing written");
        std::thread::sleep(Duration::from_millis(50));
    }
    // ...then another process takes what is left of the disk.
    {
        use std::io::Write;
        let mut filler = std::fs::File::create(disk.0.join("filler")).unwrap();
        let block = vec![0u8; 1 << 16];
        while filler.write_all(&block).is_ok() {}
    }
    let s = wait_recording_stopped(&srv, 60);
    let reason = s["recording_stopped"]["reason"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(reason.contains("writing the file failed"), "{reason}");
    assert!(s["recording"].is_null(), "{s}");
    // Marked in the list, said on stderr (Rerun's own error and Felis's line).
    let list = srv.get("/api/recordings");
    assert_eq!(list["recordings"][0]["name"], "cut", "{list}");
    assert_eq!(list["recordings"][0]["stopped"], reason.as_str(), "{list}");
    let said = std::fs::read_to_string(&stderr).unwrap();
    assert!(said.contains("recording `cut` stopped"), "{said}");
    assert!(said.contains("Failed to write"), "{said}");
    // What reached the disk still exports: the steps whose every channel was written.
    assert!(export_rows(&file, "cut-export") > 100);
}

#[test]
fn sigkill_while_recording_loses_at_most_the_flush_interval() {
    use rerun::dataframe::{
        ChunkStoreConfig, EntityPath, QueryEngine, QueryExpression, StoreKind, ViewContentsSelector,
    };
    let dir = temp_dir("sigkill");
    let mut srv = Server::start(&[
        "--rerun-port",
        "0",
        "--recordings-dir",
        dir.to_str().unwrap(),
    ]);
    srv.wait_sim(1.0);
    srv.ok("POST", "/api/recordings", json!({"name": "killed"}));
    let t0 = srv.get("/api/state")["t"].as_f64().unwrap();
    let t_kill = srv.wait_sim(t0 + 5.0)["t"].as_f64().unwrap();
    srv.child.kill().unwrap();
    srv.child.wait().unwrap();
    // What the file holds: the traces at 200 Hz of simulated time (rate 1).
    let path = dir.join("killed.rrd");
    let engines = QueryEngine::from_rrd_filepath(&ChunkStoreConfig::DEFAULT, &path).unwrap();
    let (_, engine) = engines
        .iter()
        .find(|(id, _)| id.kind() == StoreKind::Recording)
        .expect("a recording store");
    let mut contents = std::collections::BTreeMap::new();
    contents.insert(
        EntityPath::parse_forgiving("/left/muscles/activation"),
        None,
    );
    let rows = engine
        .query(QueryExpression {
            view_contents: Some(ViewContentsSelector(contents)),
            filtered_index: Some("sim_time".into()),
            ..Default::default()
        })
        .num_rows();
    let lost = (t_kill - t0) - rows as f64 / 200.0;
    eprintln!(
        "SIGKILL after {:.2} s of recording: {rows} rows, {lost:.2} s lost",
        t_kill - t0
    );
    // The documented bound (docs/server.md): at most 0.5 s, twice the flush interval.
    assert!(
        lost <= 0.5,
        "lost {lost:.2} s, more than the documented 0.5 s"
    );
    assert!(rows > 0);
    // The Rerun CLI's own check loads and interprets what is there; only the footer (the
    // index written on close) is missing.
    let (ok, text) = rerun_cli(&[
        "rrd",
        "verify",
        "--check-footers",
        "false",
        path.to_str().unwrap(),
    ]);
    assert!(ok && text.contains("1 file verified"), "{text}");
    let (_, text) = rerun_cli(&["rrd", "verify", path.to_str().unwrap()]);
    assert!(text.contains("Missing RRD footer"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stream_client_that_never_reads_holds_nothing_up() {
    let srv = Server::start(&["--rerun-port", "0"]);
    let addr = srv.base.strip_prefix("http://").unwrap().to_string();
    // Five clients that ask for the stream and never read a byte of it, on receive buffers
    // of a few kB (with the default ones the buffers took about 100 s to fill).
    let idle: Vec<std::net::TcpStream> = (0..5)
        .map(|_| {
            let mut c = small_buffer_connection(&addr);
            std::io::Write::write_all(
                &mut c,
                format!("GET /api/stream HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes(),
            )
            .unwrap();
            c
        })
        .collect();
    // Held up for real: each client's receive queue is full and the server's send queue
    // behind it holds data it cannot send, before the measurement starts.
    let server_port = addr.rsplit(':').next().unwrap().parse::<u16>().unwrap();
    let full = std::time::Instant::now();
    loop {
        let queues: Vec<(u64, u64)> = idle
            .iter()
            .map(|c| {
                let port = c.local_addr().unwrap().port();
                let sent = tcp_queue(server_port, port).map_or(0, |q| q.0);
                let received = tcp_queue(port, server_port).map_or(0, |q| q.1);
                (sent, received)
            })
            .collect();
        if queues.iter().all(|&(s, r)| s >= 8192 && r >= 2048) {
            eprintln!("send and receive queues (bytes): {queues:?}");
            break;
        }
        assert!(
            full.elapsed() < Duration::from_secs(30),
            "the never-reading clients' buffers did not fill: {queues:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let (w0, t0) = (
        std::time::Instant::now(),
        srv.get("/api/state")["t"].as_f64().unwrap(),
    );
    let mut worst = Duration::ZERO;
    while w0.elapsed() < Duration::from_secs(8) {
        let c = std::time::Instant::now();
        srv.get("/api/state");
        worst = worst.max(c.elapsed());
        std::thread::sleep(Duration::from_millis(100));
    }
    let sim = srv.get("/api/state")["t"].as_f64().unwrap() - t0;
    let wall = w0.elapsed().as_secs_f64();
    // Paced to wall time within 2 % (a debug build on a busy machine), requests answered.
    assert!(
        (sim / wall - 1.0).abs() < 0.02,
        "{sim:.3} s simulated in {wall:.3} s"
    );
    assert!(
        worst < Duration::from_millis(500),
        "a state request took {worst:?}"
    );
}

/// The (send, receive) queue in bytes of the loopback TCP socket from `local` to `remote`
/// port (Linux: /proc/net/tcp's tx_queue and rx_queue), if there is one.
fn tcp_queue(local: u16, remote: u16) -> Option<(u64, u64)> {
    let table = std::fs::read_to_string("/proc/net/tcp").ok()?;
    let port = |a: &str| u16::from_str_radix(a.rsplit(':').next()?, 16).ok();
    table.lines().skip(1).find_map(|l| {
        let f: Vec<&str> = l.split_whitespace().collect();
        if port(f.get(1)?)? != local || port(f.get(2)?)? != remote {
            return None;
        }
        let (tx, rx) = f.get(4)?.split_once(':')?;
        Some((
            u64::from_str_radix(tx, 16).ok()?,
            u64::from_str_radix(rx, 16).ok()?,
        ))
    })
}

/// One HTTP/1.1 request written as given (the head's lines, then Content-Length and the
/// body): its status and body. Nothing is added, so a test controls Host, Origin and
/// Content-Type exactly.
fn raw_request(addr: &str, head: &str, body: &str) -> (u16, String) {
    use std::io::{Read, Write};
    let mut c = std::net::TcpStream::connect(addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        c,
        "{head}Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut text = String::new();
    c.read_to_string(&mut text).unwrap();
    let status = text
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no status in {text:?}"));
    let body = text
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .to_string();
    (status, body)
}

fn addr_of(srv: &Server) -> String {
    srv.base.strip_prefix("http://").unwrap().to_string()
}

/// A parameter overlay on `tuned` setting one value.
fn overlay(path: &str, value: f64) -> serde_json::Value {
    json!({"params": {"name": "probe", "description": "one value changed", "base": "tuned",
        "overrides": {path: {"value": value, "source": "gap"}}}})
}

/// Issue 30: a reset to a set the loop cannot run live (1e8 solver iterations, a
/// nanosecond step, fall limits outside the physical range) is refused with the field
/// named, and the server goes on answering and stepping.
#[test]
fn a_reset_the_loop_cannot_run_live_is_refused_and_the_server_goes_on() {
    let srv = Server::start(&["--rerun-port", "0"]);
    for (path, value) in [
        ("sim.solver_iterations", 1e8),
        ("sim.dt_ms", 1e-6),
        ("sim.fall.hip_height_min", -1e9),
        ("sim.fall.pitch_max_deg", 1e9),
        ("sim.fall.stall_s", 1e9),
    ] {
        let body = overlay(path, value).to_string();
        let (code, v) = srv.call("POST", "/api/reset", Some(&body));
        let field = format!("params.{path}.value");
        assert_eq!(
            (code, v["field"].as_str()),
            (422, Some(field.as_str())),
            "{path} = {value}: {v}"
        );
        // The loop still takes commands.
        let (code, v) = srv.call("PUT", "/api/psi", Some(r#"{"psi": 0.3}"#));
        assert_eq!(code, 200, "PUT /api/psi after {path} = {value}: {v}");
    }
    // And still steps; the bounds are those `GET /api/limits` states.
    let t = srv.get("/api/state")["t"].as_f64().unwrap();
    srv.wait_sim(t + 0.5);
    let bounds = &srv.get("/api/limits")["params"];
    assert_eq!(
        bounds["sim.solver_iterations"],
        json!([1.0, 16.0]),
        "{bounds}"
    );
    // A set within the bounds is accepted and runs.
    srv.ok("POST", "/api/reset", overlay("sim.solver_iterations", 2.0));
    srv.wait_sim(0.5);
}

/// Issue 30: values that could never act (a ramp of 1e308 s, a force for 5e-324 s) are
/// refused, and pushes in flight are capped (429, the field named).
#[test]
fn ramps_durations_and_pushes_in_flight_are_bounded() {
    let srv = Server::start(&["--rerun-port", "0", "--no-auto-start"]);
    let limits = srv.get("/api/limits");
    for (path, body, field) in [
        ("/api/psi", r#"{"psi": 0.3, "ramp_s": 1e308}"#, "ramp_s"),
        (
            "/api/perturb",
            r#"{"body": "pelvis", "force": [1, 0], "duration_s": 5e-324}"#,
            "duration_s",
        ),
    ] {
        let (code, v) = srv.call(
            if field == "ramp_s" { "PUT" } else { "POST" },
            path,
            Some(body),
        );
        assert_eq!(
            (code, v["field"].as_str()),
            (422, Some(field)),
            "{body}: {v}"
        );
    }
    // Paused, impulses queue for the next step and forces stay in flight: up to each
    // cap they are taken, then refused.
    srv.ok("POST", "/api/pause", json!({}));
    for (cap, push, field) in [
        (
            "impulses_queued_max",
            r#"{"body": "pelvis", "impulse": [2, 0]}"#,
            "impulse",
        ),
        (
            "forces_active_max",
            r#"{"body": "spine", "force": [50, 0], "duration_s": 10}"#,
            "force",
        ),
    ] {
        let max = limits[cap].as_u64().unwrap();
        assert!((1..=10).contains(&max), "{limits}");
        for i in 0..=max {
            let (code, v) = srv.call("POST", "/api/perturb", Some(push));
            if i < max {
                assert_eq!(code, 200, "{field} {i}: {v}");
            } else {
                assert_eq!((code, v["field"].as_str()), (429, Some(field)), "{v}");
            }
        }
    }
    // A reset clears them.
    srv.ok("POST", "/api/reset", json!({}));
    srv.ok(
        "POST",
        "/api/perturb",
        json!({"body": "pelvis", "impulse": [2, 0]}),
    );
}

/// Issue 30: a cross-site page cannot drive the server (a text/plain form post, a foreign
/// Origin), and DNS rebinding cannot read it (a foreign Host header).
#[test]
fn cross_site_requests_and_foreign_hosts_are_refused() {
    let srv = Server::start(&["--rerun-port", "0"]);
    let addr = addr_of(&srv);
    let post = |headers: &str| {
        raw_request(
            &addr,
            &format!("POST /api/pause HTTP/1.1\r\nHost: {addr}\r\n{headers}"),
            "{}",
        )
    };
    // A form post from another site: text/plain (no preflight), foreign Origin.
    let (code, body) = post("Content-Type: text/plain\r\nOrigin: http://evil.example\r\n");
    assert_eq!(code, 403, "{body}");
    let (code, body) = post("Content-Type: application/json\r\nOrigin: http://evil.example\r\n");
    assert_eq!(code, 403, "{body}");
    let (code, body) = post("Content-Type: application/json\r\nOrigin: null\r\n");
    assert_eq!(code, 403, "{body}");
    // Not JSON, even without an Origin; and no content type at all.
    for headers in [
        "Content-Type: text/plain\r\n",
        "Content-Type: application/x-www-form-urlencoded\r\n",
        "",
    ] {
        let (code, body) = post(headers);
        assert_eq!(code, 415, "{headers:?}: {body}");
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(v["field"], "Content-Type", "{v}");
    }
    assert_eq!(
        srv.get("/api/state")["paused"],
        false,
        "a refused pause applied"
    );
    // The same origin, JSON: applied.
    let (code, body) = post(&format!(
        "Content-Type: application/json; charset=utf-8\r\nOrigin: http://{addr}\r\n"
    ));
    assert_eq!(code, 200, "{body}");
    assert_eq!(srv.get("/api/state")["paused"], true);
    // DNS rebinding: a page of evil.example whose name now resolves to 127.0.0.1 reads
    // with its own Host header.
    let port = addr.rsplit(':').next().unwrap();
    let get = |host: &str| {
        raw_request(
            &addr,
            &format!("GET /api/state HTTP/1.1\r\nHost: {host}\r\n"),
            "",
        )
        .0
    };
    for host in [
        format!("evil.example:{port}"),
        "evil.example".to_string(),
        format!("localhost.evil.example:{port}"),
        format!("127.0.0.1.evil.example:{port}"),
    ] {
        assert_eq!(get(&host), 403, "{host}");
    }
    for host in [
        format!("localhost:{port}"),
        format!("LOCALHOST:{port}"),
        format!("127.0.0.1:{port}"),
        format!("[::1]:{port}"),
        "localhost".to_string(),
    ] {
        assert_eq!(get(&host), 200, "{host}");
    }
    // The refusal is documented.
    let doc = srv.get("/api/openapi.json");
    assert!(doc["paths"]["/api/state"]["get"]["responses"]["403"].is_object());
    assert!(doc["paths"]["/api/pause"]["post"]["responses"]["415"].is_object());
}

/// Issue 30: the names a user allows (`--allow-host`, `--allow-origin`) are served.
#[test]
fn allowed_hosts_and_origins_are_served() {
    let srv = Server::start(&[
        "--rerun-port",
        "0",
        "--allow-host",
        "felis.example",
        "--allow-host",
        "lab-pc",
        "--allow-origin",
        "http://dash.example:3000",
    ]);
    let addr = addr_of(&srv);
    let req = |method: &str, path: &str, headers: &str| {
        raw_request(
            &addr,
            &format!("{method} {path} HTTP/1.1\r\n{headers}"),
            if method == "GET" { "" } else { "{}" },
        )
        .0
    };
    assert_eq!(
        req("GET", "/api/state", "Host: felis.example:8080\r\n"),
        200
    );
    assert_eq!(req("GET", "/api/state", "Host: Felis.Example\r\n"), 200);
    assert_eq!(req("GET", "/api/state", "Host: lab-pc:80\r\n"), 200);
    assert_eq!(req("GET", "/api/state", "Host: other.example\r\n"), 403);
    let json = "Content-Type: application/json\r\n";
    assert_eq!(
        req(
            "POST",
            "/api/pause",
            &format!("Host: felis.example\r\nOrigin: http://felis.example\r\n{json}")
        ),
        200
    );
    assert_eq!(
        req(
            "POST",
            "/api/resume",
            &format!("Host: {addr}\r\nOrigin: http://dash.example:3000\r\n{json}")
        ),
        200
    );
    assert_eq!(
        req(
            "POST",
            "/api/pause",
            &format!("Host: {addr}\r\nOrigin: http://dash.example:3001\r\n{json}")
        ),
        403
    );
}

/// Issue 30: `/readyz` is "serving and stepping"; `/healthz` stays ok while paused.
#[test]
fn readyz_says_whether_the_loop_steps() {
    let srv = Server::start(&["--rerun-port", "0"]);
    srv.wait_sim(0.2);
    let (code, v) = srv.call("GET", "/readyz", None);
    assert_eq!((code, &v["ok"]), (200, &json!(true)), "{v}");
    srv.ok("POST", "/api/pause", json!({}));
    let (code, v) = srv.call("GET", "/readyz", None);
    assert_eq!((code, &v["ok"]), (503, &json!(false)), "{v}");
    let (code, v) = srv.call("GET", "/healthz", None);
    assert_eq!((code, &v["ok"]), (200, &json!(true)), "{v}");
}

/// A loopback connection with a receive buffer of a few kB: a client that never reads
/// fills it, and the server's send buffer behind it, within seconds.
fn small_buffer_connection(addr: &str) -> std::net::TcpStream {
    use std::os::fd::FromRawFd;
    let sa: std::net::SocketAddrV4 = addr.parse().unwrap();
    // SAFETY: plain socket calls on a descriptor this function owns until it is wrapped.
    unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_STREAM, 0);
        assert!(fd >= 0);
        let size: libc::c_int = 2048;
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            &size as *const _ as *const libc::c_void,
            std::mem::size_of::<libc::c_int>() as u32,
        );
        let sin = libc::sockaddr_in {
            sin_family: libc::AF_INET as libc::sa_family_t,
            sin_port: sa.port().to_be(),
            sin_addr: libc::in_addr {
                s_addr: u32::from(*sa.ip()).to_be(),
            },
            sin_zero: [0; 8],
        };
        let r = libc::connect(
            fd,
            &sin as *const _ as *const libc::sockaddr,
            std::mem::size_of::<libc::sockaddr_in>() as u32,
        );
        assert_eq!(r, 0, "connect: {}", std::io::Error::last_os_error());
        std::net::TcpStream::from_raw_fd(fd)
    }
}

/// Issue 30: SIGTERM ends the server within 5 s whatever its clients do: stream clients
/// that never read (their buffers full), a half-sent request head, a half-sent body. The
/// recording in progress is closed whole.
#[test]
fn sigterm_ends_the_server_within_5_s_whatever_the_clients_do() {
    use std::io::Write;
    let dir = temp_dir("sigterm");
    let mut srv = Server::start(&[
        "--rerun-port",
        "0",
        "--record",
        "term",
        "--recordings-dir",
        dir.to_str().unwrap(),
    ]);
    let addr = addr_of(&srv);
    let _streams: Vec<_> = (0..3)
        .map(|_| {
            let mut c = small_buffer_connection(&addr);
            write!(c, "GET /api/stream HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
            c
        })
        .collect();
    let mut head = std::net::TcpStream::connect(&addr).unwrap();
    write!(head, "GET /api/state HTTP/1.1\r\nHost: {addr}\r\n").unwrap();
    let mut body = std::net::TcpStream::connect(&addr).unwrap();
    write!(
        body,
        "PUT /api/psi HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{{\"psi\""
    )
    .unwrap();
    // The snapshots (about 3 kB, 30 a second) fill the never-read buffers meanwhile.
    srv.wait_sim(4.0);
    Command::new("kill")
        .arg(srv.child.id().to_string())
        .status()
        .unwrap();
    let sent = std::time::Instant::now();
    let status = loop {
        if let Some(s) = srv.child.try_wait().unwrap() {
            break s;
        }
        assert!(
            sent.elapsed() < Duration::from_secs(5),
            "felis serve still running 5 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    eprintln!("ended {:?} after SIGTERM: {status}", sent.elapsed());
    assert!(status.success(), "{status}");
    verify(&dir.join("term.rrd"));
}

/// `--access-log`: a line per request with method, path, status and latency on stderr,
/// refusals included, and never the query (which may carry a token).
#[test]
fn the_access_log_has_a_line_per_request_and_no_query() {
    use std::io::{BufRead, Read};
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_felis"))
        .args([
            "serve",
            "--bind",
            "127.0.0.1:0",
            "--rerun-port",
            "0",
            "--access-log",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = line
        .trim()
        .strip_prefix("felis: listening on ")
        .unwrap()
        .to_string();
    let state = ureq::get(&format!("{base}/api/state?access_token=hidden-secret")).call();
    assert_eq!(state.unwrap().status(), 200);
    let refused = ureq::put(&format!("{base}/api/psi"))
        .set("Content-Type", "text/plain")
        .send_string(r#"{"psi": 0.3}"#);
    assert!(matches!(refused, Err(ureq::Error::Status(415, _))));
    child.kill().unwrap();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let _ = child.wait();
    let logged = |m: &str, p: &str, code: u16| {
        err.lines()
            .any(|l| l.starts_with(&format!("felis: {m} {p} {code} ")) && l.ends_with(" ms"))
    };
    assert!(logged("GET", "/api/state", 200), "{err}");
    assert!(logged("PUT", "/api/psi", 415), "{err}");
    assert!(!err.contains("hidden-secret"), "{err}");
}

/// A process's resident memory in kB: `field` VmHWM (peak) or VmRSS (now) of
/// /proc/PID/status.
/// Twenty parallel downloads of a 50 MB recording stream from disk: each arrives whole
/// with its length announced, and the server's peak resident memory grows by less than
/// half a file (read whole into memory, they added about a GB).
#[test]
fn parallel_downloads_of_a_large_recording_stream_from_disk() {
    use std::io::Read;
    let dir = temp_dir("downloads");
    let len: u64 = 50 << 20;
    // Sparse: no disk space; it reads as zeros.
    std::fs::File::create(dir.join("big.rrd"))
        .unwrap()
        .set_len(len)
        .unwrap();
    let srv = Server::start(&[
        "--rerun-port",
        "0",
        "--recordings-dir",
        dir.to_str().unwrap(),
    ]);
    srv.wait_sim(0.5);
    let before = peak_rss_kb(srv.child.id());
    let url = format!("{}/api/recordings/big", srv.base);
    let downloads: Vec<_> = (0..20)
        .map(|_| {
            let url = url.clone();
            std::thread::spawn(move || {
                let resp = ureq::get(&url)
                    .timeout(Duration::from_secs(120))
                    .call()
                    .unwrap();
                let announced = resp.header("Content-Length").map(str::to_string);
                let mut body = resp.into_reader();
                let (mut buf, mut n) = (vec![0u8; 1 << 16], 0u64);
                loop {
                    let k = body.read(&mut buf).unwrap();
                    if k == 0 {
                        break;
                    }
                    assert!(buf[..k].iter().all(|&b| b == 0));
                    n += k as u64;
                }
                (announced, n)
            })
        })
        .collect();
    for d in downloads {
        let (announced, n) = d.join().unwrap();
        assert_eq!(n, len);
        assert_eq!(announced, Some(len.to_string()));
    }
    let grew_mb = (peak_rss_kb(srv.child.id()) - before) as f64 / 1024.0;
    assert!(
        grew_mb < 25.0,
        "20 downloads of a 50 MB recording raised the server's peak memory by {grew_mb:.0} MB"
    );
    drop(srv);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Raise this test process's open-file limit to its hard limit; the limit now in force.
fn raise_own_file_limit() -> u64 {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit/setrlimit only touch the struct passed.
    unsafe {
        assert_eq!(libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim), 0);
        lim.rlim_cur = lim.rlim_max;
        libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
        libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim);
    }
    lim.rlim_cur
}

/// Whether the server has closed `c`: a read gives end of file or a reset (not a timeout).
fn closed_by_server(mut c: &std::net::TcpStream, within: Duration) -> bool {
    use std::io::Read;
    c.set_read_timeout(Some(within)).unwrap();
    let mut buf = [0u8; 256];
    match c.read(&mut buf) {
        Ok(0) => true,
        Ok(_) => false,
        Err(e) => !matches!(
            e.kind(),
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
        ),
    }
}

/// Issue 30, item 3: 2,000 connections that sent half a request head do not keep
/// `/healthz` from answering within 100 ms (once 1,100 of them locked the server out); the
/// server closes them after its head timeout; beyond its connection cap a new connection
/// is closed at once, and the server answers again once the cap's connections are gone.
#[test]
fn half_sent_requests_neither_lock_the_server_out_nor_stay_open() {
    use std::io::Write;
    let files = raise_own_file_limit();
    let srv = Server::start(&["--rerun-port", "0"]);
    let addr = addr_of(&srv);
    let limits = srv.get("/api/limits");
    let cap = limits["connections_max"].as_u64().unwrap() as usize;
    let head_timeout = limits["head_timeout_s"].as_f64().unwrap();
    assert!(
        cap >= 2100,
        "a cap of {cap} connections (ulimit -Hn too low?)"
    );
    assert!(
        files as usize > cap + 200,
        "this test needs {cap} files, has {files}"
    );
    let half_sent = |n: usize| -> Vec<std::net::TcpStream> {
        (0..n)
            .map(|_| {
                let mut c = std::net::TcpStream::connect(&addr).unwrap();
                write!(c, "GET /api/state HTTP/1.1\r\nHost: {addr}\r\n").unwrap();
                c
            })
            .collect()
    };
    let mut held = half_sent(2000);
    let mut took: Vec<Duration> = (0..5)
        .map(|_| {
            let c = std::time::Instant::now();
            let (code, body) = raw_request(
                &addr,
                &format!("GET /healthz HTTP/1.1\r\nHost: {addr}\r\n"),
                "",
            );
            assert_eq!(code, 200, "{body}");
            c.elapsed()
        })
        .collect();
    took.sort();
    assert!(
        took[2] < Duration::from_millis(100),
        "/healthz took {took:?} beside 2,000 half-sent requests"
    );
    // Fill the cap (once the /healthz connections are gone): the next connection is
    // closed at once.
    std::thread::sleep(Duration::from_millis(300));
    held.extend(half_sent(cap - held.len()));
    let filled = std::time::Instant::now();
    let over = std::net::TcpStream::connect(&addr).unwrap();
    assert!(
        closed_by_server(&over, Duration::from_secs(3)),
        "a connection beyond the cap of {cap} stayed open"
    );
    // After the head timeout every half-sent request is closed and the server answers.
    let wait = Duration::from_secs_f64(head_timeout + 1.5).saturating_sub(filled.elapsed());
    std::thread::sleep(wait);
    let open = held
        .iter()
        .filter(|c| !closed_by_server(c, Duration::from_millis(100)))
        .count();
    assert_eq!(
        open, 0,
        "{open} half-sent requests open after {head_timeout} s"
    );
    let (code, _) = raw_request(
        &addr,
        &format!("GET /healthz HTTP/1.1\r\nHost: {addr}\r\n"),
        "",
    );
    assert_eq!(code, 200);
}
