//! End-to-end: the real `felis serve` binary on an ephemeral loopback port, driven over HTTP.
use serde_json::{json, Value};
mod common;
use common::*;
use std::io::{BufRead, BufReader};
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn serve_drive_and_refuse_bad_input() {
    let rec_dir = temp_dir("api");
    let srv = Server::start(&[
        "--rate",
        "max",
        "--psi",
        "0.1",
        "--rerun-port",
        "0",
        "--recordings-dir",
        rec_dir.to_str().unwrap(),
    ]);
    assert_eq!(srv.get("/healthz")["ok"], true);

    // The default experiment starts walking by itself.
    let s = srv.wait_sim(4.0);
    assert_eq!(s["fallen"], false, "{s}");
    assert_eq!(s["params"], "physio-p10");
    let slow = srv.speed_over(4.0);

    // Psi up: the speed goes up.
    let r = srv.ok("PUT", "/api/psi", json!({"psi": 0.4, "ramp_s": 1.0}));
    assert!(r["applied_at_step"].as_u64().unwrap() > 0);
    srv.wait_sim(srv.get("/api/state")["t"].as_f64().unwrap() + 3.0);
    let fast = srv.speed_over(4.0);
    assert!(fast > slow + 0.1, "speed {slow:.3} -> {fast:.3} m/s");
    assert!((srv.get("/api/state")["psi"].as_f64().unwrap() - 0.4).abs() < 1e-12);
    // Psi is read where it is set.
    let now = srv.get("/api/psi");
    assert!((now["psi"].as_f64().unwrap() - 0.4).abs() < 1e-12, "{now}");
    assert!(now["t"].as_f64().unwrap() > 0.0, "{now}");

    // A push on the pelvis is accepted and applied at a step boundary.
    srv.ok(
        "POST",
        "/api/perturb",
        json!({"body": "pelvis", "impulse": [0.2, 0.0]}),
    );
    srv.ok(
        "POST",
        "/api/perturb",
        json!({"body": "spine", "force": [2.0, 0.0], "duration_s": 0.2}),
    );

    // Pause: time stands still; resume: it moves again.
    srv.ok("POST", "/api/pause", json!({}));
    let t0 = srv.get("/api/state")["t"].as_f64().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let s = srv.get("/api/state");
    assert_eq!(s["paused"], true);
    assert_eq!(s["t"].as_f64().unwrap(), t0);
    srv.ok("POST", "/api/resume", json!({}));
    srv.wait_sim(t0 + 0.5);

    let m = srv.get("/api/metrics");
    assert!(m["legs"]["left"]["steps"].as_u64().unwrap() >= 5, "{m}");
    assert!(!m["recent"]["left"].as_array().unwrap().is_empty());
    assert_eq!(srv.get("/api/params")["name"], "physio-p10");

    // Bad input: each a 4xx JSON error, naming the field where there is one.
    let bad: &[(&str, &str, &str, Option<&str>)] = &[
        ("PUT", "/api/psi", "{\"psi\": 1.5}", Some("psi")),
        ("PUT", "/api/psi", "{\"psi\": -0.1}", Some("psi")),
        ("PUT", "/api/psi", "{\"psi\": \"fast\"}", Some("psi")),
        (
            "PUT",
            "/api/psi",
            "{\"psi\": 0.3, \"ramp_s\": -1}",
            Some("ramp_s"),
        ),
        (
            "PUT",
            "/api/psi",
            "{\"psi\": 0.3, \"speed\": 1}",
            Some("speed"),
        ),
        ("PUT", "/api/psi", "{\"psi\": 1e400}", None),
        // Malformed JSON names the whole body ("$"); its message says where it broke.
        ("PUT", "/api/psi", "{\"psi\": 0.3", Some("$")),
        ("PUT", "/api/psi", "not json", Some("$")),
        (
            "POST",
            "/api/first-step",
            "{\"leg\": \"middle\"}",
            Some("leg"),
        ),
        ("POST", "/api/first-step", "{}", Some("leg")),
        (
            "POST",
            "/api/perturb",
            "{\"body\": \"tail\", \"impulse\": [0.1, 0]}",
            Some("body"),
        ),
        (
            "POST",
            "/api/perturb",
            "{\"body\": \"pelvis\", \"impulse\": [1000, 0]}",
            Some("impulse"),
        ),
        (
            "POST",
            "/api/perturb",
            "{\"body\": \"pelvis\", \"impulse\": [0.1]}",
            Some("impulse"),
        ),
        (
            "POST",
            "/api/perturb",
            "{\"body\": \"pelvis\", \"force\": [1, 0]}",
            Some("duration_s"),
        ),
        (
            "POST",
            "/api/perturb",
            "{\"body\": \"pelvis\", \"force\": [1, 0], \"duration_s\": -2}",
            Some("duration_s"),
        ),
        (
            "POST",
            "/api/perturb",
            "{\"body\": \"pelvis\"}",
            Some("impulse"),
        ),
        ("PUT", "/api/rate", "{\"rate\": 0}", Some("rate")),
        ("PUT", "/api/rate", "{\"rate\": \"warp\"}", Some("rate")),
        (
            "POST",
            "/api/reset",
            "{\"params\": \"nosuchset\"}",
            Some("params"),
        ),
        (
            "POST",
            "/api/reset",
            "{\"params\": {\"name\": \"x\"}}",
            Some("params.description"),
        ),
        ("GET", "/api/nothing", "", None),
        ("DELETE", "/api/state", "", None),
    ];
    for (method, path, body, field) in bad {
        let (status, v) = srv.call(method, path, (!body.is_empty()).then_some(*body));
        assert!(
            (400..500).contains(&status),
            "{method} {path} {body}: status {status} {v}"
        );
        assert!(v["error"].is_string(), "{method} {path} {body}: {v}");
        if let Some(f) = field {
            assert_eq!(v["field"], *f, "{method} {path} {body}: {v}");
        }
        if v["field"] == "$" {
            let e = v["error"].as_str().unwrap();
            assert!(e.contains("line 1 column"), "{method} {path} {body}: {v}");
        }
    }
    // Nothing of that changed Psi, and the loop still steps.
    let s = srv.get("/api/state");
    assert!((s["psi"].as_f64().unwrap() - 0.4).abs() < 1e-12);
    srv.wait_sim(s["t"].as_f64().unwrap() + 0.5);

    // The OpenAPI document (made from the router's own table) lists every operation,
    // and each answers with a status it documents: GETs as they are, the others with an
    // empty body (refused, or a pause, undone below).
    let doc = srv.get("/api/openapi.json");
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    assert!(paths.len() >= 19, "{:?}", paths.keys());
    // The bearer token is a security scheme; what needs it (state changes, the stream)
    // lists it beside no-auth (a server without --token needs none).
    assert_eq!(
        doc["components"]["securitySchemes"]["bearer"]["scheme"],
        "bearer"
    );
    let mut ids = std::collections::BTreeSet::new();
    for (path, ops) in paths {
        for (method, op) in ops.as_object().unwrap() {
            // A summary, and an operationId that reads as a verb and a noun (camelCase).
            let id = op["operationId"].as_str().unwrap();
            assert!(
                id.starts_with(|c: char| c.is_ascii_lowercase())
                    && id.chars().all(|c| c.is_ascii_alphanumeric())
                    && id.chars().any(|c| c.is_ascii_uppercase())
                    && ids.insert(id.to_string()),
                "{method} {path}: operationId {id}"
            );
            assert!(
                op["summary"].as_str().is_some_and(|s| s.len() > 10),
                "{method} {path}"
            );
            let guarded = method != "get" || path == "/api/stream";
            assert_eq!(
                op["security"],
                if guarded {
                    json!([{}, {"bearer": []}])
                } else {
                    Value::Null
                },
                "{method} {path}"
            );
            let method = method.to_uppercase();
            if method == "POST" && path == "/api/reset" {
                continue; // resets the run this test goes on with; driven below
            }
            let url = format!("{}{}", srv.base, path.replace("{name}", "nosuch"));
            let req = ureq::request(&method, &url).timeout(Duration::from_secs(10));
            let res = if method == "GET" {
                req.call()
            } else {
                req.set("Content-Type", "application/json")
                    .send_string("{}")
            };
            let status = match res {
                Ok(r) => r.status(),
                Err(ureq::Error::Status(code, _)) => code,
                Err(e) => panic!("{method} {path}: {e}"),
            };
            let documented = op["responses"].as_object().unwrap();
            assert!(
                documented.contains_key(&status.to_string()),
                "{method} {path} answered {status}, documented {:?}",
                documented.keys()
            );
        }
    }
    srv.ok("POST", "/api/resume", json!({}));

    // Record a few seconds through the API, stop, list, download, verify with rerun.
    srv.ok("POST", "/api/recordings", json!({"name": "api-walk"}));
    assert_eq!(srv.get("/api/state")["recording"], "api-walk");
    let t = srv.get("/api/state")["t"].as_f64().unwrap();
    srv.wait_sim(t + 2.0);
    // Valid, but a recording is in progress: a conflict.
    let (code, v) = srv.call("POST", "/api/recordings", Some(r#"{"name": "other"}"#));
    assert_eq!(code, 409, "{v}");
    for (body, status) in [
        (json!({"name": "../escape"}), 422),
        (json!({"name": "/abs/path"}), 422),
        (json!({"name": "nul\u{0}byte"}), 422),
        (json!({"name": "x".repeat(65)}), 422),
        (json!({"name": ""}), 422),
    ] {
        let (code, v) = srv.call("POST", "/api/recordings", Some(&body.to_string()));
        assert_eq!(code, status, "{body}: {v}");
        assert_eq!(v["field"], "name", "{body}: {v}");
    }
    let (code, _) = srv.call("GET", "/api/recordings/api-walk", None);
    assert_eq!(code, 409, "download while recording");
    srv.ok("DELETE", "/api/recordings/current", json!({}));
    let (code, v) = srv.call("DELETE", "/api/recordings/current", None);
    assert_eq!(code, 409, "nothing to stop: {v}");
    // The name is taken now.
    let (code, v) = srv.call("POST", "/api/recordings", Some(r#"{"name": "api-walk"}"#));
    assert_eq!(code, 409, "{v}");
    let list = srv.get("/api/recordings");
    assert_eq!(list["recordings"][0]["name"], "api-walk", "{list}");
    let resp = ureq::get(&format!("{}/api/recordings/api-walk", srv.base))
        .call()
        .unwrap();
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut resp.into_reader(), &mut bytes).unwrap();
    let downloaded = rec_dir.join("downloaded.rrd");
    std::fs::write(&downloaded, &bytes).unwrap();
    verify(&downloaded);
    for bad in ["..%2Fetc%2Fpasswd", "nosuch", "a.b"] {
        let (code, v) = srv.call("GET", &format!("/api/recordings/{bad}"), None);
        assert!((400..500).contains(&code), "{bad}: {code} {v}");
    }

    // Reset to a named set restarts the run with it.
    srv.ok("POST", "/api/reset", json!({"params": "tuned"}));
    assert!(srv.get("/api/state")["t"].as_f64().unwrap() < s["t"].as_f64().unwrap());
}

#[test]
fn stream_carries_snapshots_and_gait_events() {
    let srv = Server::start(&["--rate", "max", "--rerun-port", "0"]);
    let resp = ureq::get(&format!("{}/api/stream", srv.base))
        .timeout(Duration::from_secs(20))
        .call()
        .unwrap();
    assert!(resp
        .header("content-type")
        .unwrap_or("")
        .starts_with("text/event-stream"));
    let mut reader = BufReader::new(resp.into_reader());
    let (mut snapshots, mut touchdowns, mut last_t) = (0, 0, -1.0);
    let start = Instant::now();
    let mut kind = String::new();
    while (snapshots < 20 || touchdowns < 2) && start.elapsed() < Duration::from_secs(15) {
        let mut line = String::new();
        reader.read_line(&mut line).unwrap();
        if let Some(k) = line.strip_prefix("event: ") {
            kind = k.trim().to_string();
        } else if let Some(data) = line.strip_prefix("data: ") {
            let v: Value = serde_json::from_str(data.trim()).unwrap();
            match kind.as_str() {
                "snapshot" => {
                    let t = v["t"].as_f64().unwrap();
                    assert!(t >= last_t, "snapshots go forward in time");
                    last_t = t;
                    snapshots += 1;
                }
                "event" => touchdowns += usize::from(v["kind"] == "touch_down"),
                other => panic!("unknown event kind {other}"),
            }
        }
    }
    assert!(
        snapshots >= 20 && touchdowns >= 2,
        "{snapshots} snapshots, {touchdowns} touch-downs"
    );
}

/// The ids of the first `n` `event` messages of the stream (each checked to carry one),
/// opened with `Last-Event-ID` if given.
fn event_ids(srv: &Server, last: Option<u64>, n: usize) -> Vec<u64> {
    let mut req = ureq::get(&format!("{}/api/stream", srv.base)).timeout(Duration::from_secs(20));
    if let Some(k) = last {
        req = req.set("Last-Event-ID", &k.to_string());
    }
    let mut reader = BufReader::new(req.call().unwrap().into_reader());
    let (mut ids, mut kind, mut id) = (Vec::new(), String::new(), None);
    while ids.len() < n {
        let mut line = String::new();
        assert!(reader.read_line(&mut line).unwrap() > 0, "the stream ended");
        let line = line.trim_end();
        if let Some(k) = line.strip_prefix("event: ") {
            kind = k.to_string();
        } else if let Some(k) = line.strip_prefix("id: ") {
            id = Some(k.parse::<u64>().unwrap());
        } else if line.is_empty() && !kind.is_empty() {
            if kind == "event" {
                ids.push(id.expect("an event without id"));
            }
            (kind, id) = (String::new(), None);
        }
    }
    ids
}

/// Every `event` has an id, one more than the last; a client that reconnects with
/// `Last-Event-ID` gets the events it missed while away, none twice, none lost.
#[test]
fn a_stream_resumes_from_last_event_id() {
    let srv = Server::start(&["--rate", "max", "--rerun-port", "0"]);
    let first = event_ids(&srv, None, 5);
    assert!(first.windows(2).all(|w| w[1] == w[0] + 1), "{first:?}");
    // Away while the walk goes on (at rate max, dozens of events).
    srv.wait_sim(srv.get("/api/state")["t"].as_f64().unwrap() + 2.0);
    let last = *first.last().unwrap();
    let resumed = event_ids(&srv, Some(last), 20);
    let want: Vec<u64> = (last + 1..last + 21).collect();
    assert_eq!(resumed, want, "resumed after {last}");
    // Without the header a client starts now: nothing of the past.
    let fresh = event_ids(&srv, None, 1);
    assert!(fresh[0] > last + 20, "{fresh:?}");
}

/// Run the Rerun CLI (installed from PyPI by .ci/run: rerun-sdk, same version as the crate).
/// `felis record` of 2 s at Psi 0.3.
fn felis_record(path: &std::path::Path) {
    let st = Command::new(env!("CARGO_BIN_EXE_felis"))
        .args([
            "record",
            "--psi",
            "0.3",
            "--duration",
            "2",
            "--out",
            path.to_str().unwrap(),
        ])
        .status()
        .unwrap();
    assert!(st.success(), "felis record failed");
}

#[test]
fn headless_recordings_are_valid_and_reproducible() {
    let dir = temp_dir("record");
    let paths = [dir.join("a.rrd"), dir.join("b.rrd")];
    for p in &paths {
        felis_record(p);
        verify(p);
    }
    // Unordered: the Rerun data model is unordered (static chunks may flush in any order).
    let (same, text) = rerun_cli(&[
        "rrd",
        "compare",
        "--unordered",
        paths[0].to_str().unwrap(),
        paths[1].to_str().unwrap(),
    ]);
    assert!(same, "two recordings of the same inputs differ: {text}");
    // Self-describing: name, Felis version and revision, the parameter set and its hash,
    // the protocol, as recording properties.
    // The blueprint's ids come from the layout, not from chance: both files hold the same.
    let ids = |p: &std::path::Path| {
        let (_, text) = rerun_cli(&["rrd", "print", p.to_str().unwrap()]);
        let mut ids: Vec<String> = text
            .split_whitespace()
            .filter(|w| w.starts_with("/view/") || w.starts_with("/container/"))
            .map(String::from)
            .collect();
        ids.sort();
        ids.dedup();
        ids
    };
    let (a, b) = (ids(&paths[0]), ids(&paths[1]));
    assert!(a.len() >= 30, "blueprint panes: {a:?}");
    assert_eq!(a, b, "the blueprints' ids differ");
    let (_, printed) = rerun_cli(&["rrd", "print", "-vv", paths[0].to_str().unwrap()]);
    for part in [
        "/__properties/felis",
        "component: git_revision",
        "/__properties/params",
        "component: hash",
        "/__properties/experiment",
        "RecordingInfo:name",
    ] {
        assert!(printed.contains(part), "the recording lacks {part}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigterm_while_recording_leaves_a_valid_file() {
    let dir = temp_dir("sigterm");
    let port = free_port().to_string();
    let mut srv = Server::start(&[
        "--rate",
        "2",
        "--rerun-port",
        &port,
        "--viewer-port",
        "0",
        "--record",
        "killed",
        "--recordings-dir",
        dir.to_str().unwrap(),
    ]);
    // The live Rerun stream listens on loopback too.
    std::net::TcpStream::connect(("127.0.0.1", port.parse::<u16>().unwrap()))
        .expect("rerun gRPC port");
    srv.wait_sim(2.0);
    Command::new("kill")
        .args(["-TERM", &srv.child.id().to_string()])
        .status()
        .unwrap();
    let status = srv.child.wait().unwrap();
    assert!(status.success(), "felis serve exited with {status}");
    verify(&dir.join("killed.rrd"));
}

#[test]
fn recording_reads_back_with_the_dataframe_query() {
    use rerun::dataframe::{
        ChunkStoreConfig, EntityPath, QueryEngine, QueryExpression, StoreKind, ViewContentsSelector,
    };
    let dir = temp_dir("dataframe");
    let path = dir.join("walk.rrd");
    felis_record(&path);
    let engines = QueryEngine::from_rrd_filepath(&ChunkStoreConfig::DEFAULT, &path).unwrap();
    let (_, engine) = engines
        .iter()
        .find(|(id, _)| id.kind() == StoreKind::Recording)
        .expect("a recording store");
    let filter = "/**".parse().unwrap();
    let paths: Vec<String> = engine
        .iter_entity_paths_sorted(&filter)
        .map(|p| p.to_string())
        .collect();
    for expected in [
        "/figure/world/left",
        "/figure/world/right",
        "/figure/world/trunk",
        "/figure/world/contacts",
        "/figure/world/com",
        "/left/npg",
        "/left/joints/angle",
        "/left/joints/velocity",
        "/left/ground_force",
        "/left/muscles/velocity",
        "/left/phase",
        "/body/com",
        "/right/muscles/activation",
        "/left/muscles/force",
        "/left/synergies",
        "/left/gait",
        "/right/joints/limit_torque",
        "/drive/psi",
        "/drive/speed",
        "/events",
    ] {
        assert!(
            paths.iter().any(|p| p == expected),
            "{expected} missing from {paths:?}"
        );
    }
    let rows_on = |timeline: &'static str, entity: &str| {
        let mut contents = std::collections::BTreeMap::new();
        contents.insert(EntityPath::parse_forgiving(entity), None);
        engine
            .query(QueryExpression {
                view_contents: Some(ViewContentsSelector(contents)),
                filtered_index: Some(timeline.into()),
                ..Default::default()
            })
            .num_rows()
    };
    let rows = |entity: &str| rows_on("sim_time", entity);
    // 2 s of simulated time: traces at 200 Hz, the stick figure at 60 Hz.
    let traces = rows("/left/muscles/activation");
    assert!((399..=402).contains(&traces), "{traces} activation rows");
    // The same rows on the step timeline.
    assert_eq!(rows_on("step", "/left/muscles/activation"), traces);
    let figure = rows("/figure/world/left");
    assert!((119..=122).contains(&figure), "{figure} stick-figure rows");
    let _ = std::fs::remove_dir_all(&dir);
}

fn felis(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_felis"))
        .args(args)
        .output()
        .expect("run felis")
}

/// `felis` that must succeed (its stderr in the message if not), with its stdout as JSON.
fn felis_json(args: &[&str]) -> Value {
    let r = felis(args);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    serde_json::from_slice(&r.stdout).expect("JSON on stdout")
}

/// A tiny search (two free values, short runs) through the real binary: an interrupted
/// and resumed search writes the same set as an uninterrupted one, the set loads in
/// `felis run`, and bad inputs are clear errors.
#[test]
fn tune_resumes_to_the_same_set_and_the_set_runs() {
    let dir = temp_dir("tune");
    let space = tiny_space(&dir);
    let space = space.to_str().unwrap();
    let out = |tag: &str| dir.join(tag).join("t.json");
    let tune = |tag: &str, budget: &str, extra: &[&str]| {
        let o = out(tag);
        let mut args = vec!["tune", "--space", space, "--budget", budget, "--seed", "3"];
        args.extend(["--out", o.to_str().unwrap(), "--quiet"]);
        args.extend(extra);
        let r = felis(&args);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    };
    tune("straight", "12", &[]);
    // Stopped after its first generation, then resumed to the full budget.
    tune("resumed", "6", &[]);
    tune("resumed", "12", &["--resume"]);
    let set = std::fs::read_to_string(out("straight")).unwrap();
    assert_eq!(set, std::fs::read_to_string(out("resumed")).unwrap());
    let v: Value = serde_json::from_str(&set).unwrap();
    assert_eq!(v["base"], "spec");
    for (path, p) in v["overrides"].as_object().unwrap() {
        assert_eq!(p["source"], "tuned", "{path}");
    }
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("straight").join("t.report.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(report["evaluations"], 12);
    assert!(report["after"]["parts"]["total"].is_number());
    assert!(dir.join("straight").join("t.report.md").is_file());
    // The result is an ordinary parameter set.
    let o = out("straight");
    let run = felis_json(&[
        "run",
        "--params",
        o.to_str().unwrap(),
        "--psi",
        "0.2",
        "--duration",
        "0.5",
        "--warmup",
        "0",
        "--json",
    ]);
    assert_eq!(run["params"], "t");
    // One candidate's evaluation as a job: the same objective as the report's.
    let e = felis_json(&["tune", "--space", space, "--evaluate", o.to_str().unwrap()]);
    let (a, b) = (
        e["parts"]["total"].as_f64().unwrap(),
        report["after"]["parts"]["total"].as_f64().unwrap(),
    );
    assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "{a} vs {b}");
    // A checkpoint of another seed is refused; so is a bad space file.
    let r = felis(&[
        "tune",
        "--space",
        space,
        "--budget",
        "12",
        "--seed",
        "4",
        "--out",
        o.to_str().unwrap(),
        "--resume",
    ]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("seed 3, not 4"));
    let bad = dir.join("bad.json");
    std::fs::write(
        &bad,
        r#"{"free": [{"path": "body.muscles.XX.fmax", "lo": 1, "hi": 2}]}"#,
    )
    .unwrap();
    let r = felis(&[
        "tune",
        "--space",
        bad.to_str().unwrap(),
        "--budget",
        "6",
        "--out",
        o.to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    let msg = String::from_utf8_lossy(&r.stderr);
    assert!(
        msg.contains("bad.json: free[0].path: unknown parameter body.muscles.XX.fmax"),
        "{msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The shipped search from the spec's body (docs/tuning.md) walks: no fall, alternating,
/// faster at higher Psi. Guards the set against changes of the model under it, on the
/// physics it was found on (dt 0.5 ms, the 60 Hz contact): at the default dt 0.25 ms on the
/// rigid ground it steps in phase at Psi 0.05 (docs/model.md, Physics).
#[test]
fn the_shipped_walking_search_result_walks() {
    let set = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/searches/spec-tuned-w1.json"
    );
    let run = |psi: &str| {
        felis_json(&[
            "run",
            "--params",
            set,
            "--psi",
            psi,
            "--duration",
            "10",
            "--warmup",
            "3",
            "--dt",
            "0.0005",
            "--set",
            "body.ground.contact_hz=60",
            "--set",
            "body.ground.contact_damping_ratio=10",
            "--json",
        ])
    };
    let (slow, fast) = (run("0.05"), run("0.45"));
    for r in [&slow, &fast] {
        assert_eq!(r["fallen"], false, "{r}");
        let lag = r["phase_lag"].as_f64().unwrap();
        assert!((lag - 0.5).abs() < 0.1, "phase lag {lag}: {r}");
    }
    let v = |r: &Value| r["speed_m_s"].as_f64().unwrap();
    assert!(
        v(&slow) > 0.15 && v(&fast) > v(&slow) + 0.1,
        "{slow}\n{fast}"
    );
}

/// `felis robustness` through the real binary: every case has an outcome, the counts add
/// up, and the cases carry the push's phase and time; `felis params --check` exits 1 on
/// the old `tuned` set and 0 on `spec`; bad inputs are refused.
#[test]
fn robustness_scan_and_bounds_check_from_the_command_line() {
    let v = felis_json(&[
        "robustness",
        "--psi",
        "0.3",
        "--phases",
        "2",
        "--impulses",
        "0.5",
        "--psi-steps",
        "0.05,0.25",
        "--psi-step-phases",
        "2",
        "--json",
    ]);
    let count = |part: &str| -> u64 {
        v["summary"][part]["outcomes"]
            .as_object()
            .expect("outcome counts")
            .values()
            .map(|n| n.as_u64().unwrap())
            .sum()
    };
    assert_eq!(v["summary"]["pushes"]["cases"], 4);
    assert_eq!(count("pushes"), 4, "{v}");
    assert_eq!(count("psi_steps"), 4, "{v}");
    // Each step at two times half a cycle apart.
    let steps = v["psi_steps"].as_array().unwrap();
    assert!(steps[0]["t_step_s"] == 5.0 && steps[1]["t_step_s"].as_f64().unwrap() > 5.1);
    let pushes = v["pushes"].as_array().unwrap();
    assert!(pushes
        .iter()
        .any(|p| p["phase"] == 0.5 && p["impulse"] == -0.5));
    assert!(pushes
        .iter()
        .all(|p| p["t_push_s"].as_f64().unwrap() >= 5.0));
    let r = felis(&["robustness", "--psi", "1.5"]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("1.5"));
    let r = felis(&["params", "--check", "tuned"]);
    assert_eq!(r.status.code(), Some(1));
    let out = String::from_utf8_lossy(&r.stdout);
    assert!(out.contains("body.joints.limits_deg.knee.extend"), "{out}");
    assert_eq!(felis(&["params", "--check", "spec"]).status.code(), Some(0));
}

/// Wait until something listens on a loopback port.
fn wait_listening(port: u16) {
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "nothing on {port}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The Rerun CLI connected to the gRPC stream on `port`, saving what it receives to `path`
/// until dropped.
fn save_stream(port: u16, path: &std::path::Path) -> Proc {
    Proc::spawn(
        Command::new("rerun")
            .args(["--connect", &format!("rerun+http://127.0.0.1:{port}/proxy")])
            .args(["--port", &free_port().to_string(), "--save"])
            .arg(path)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null()),
    )
    .expect("the `rerun` CLI")
}

/// A user starts `rerun` first (it holds the port), then `felis serve`: Felis streams into
/// that viewer instead of failing on the taken port. The viewer here is the Rerun CLI's
/// gRPC server (headless); what reached it is read back through it.
#[test]
fn streams_into_a_viewer_that_holds_the_port() {
    let dir = temp_dir("into-viewer");
    let port = free_port();
    let _viewer = Proc::spawn(
        Command::new("rerun")
            .args([
                "--serve-grpc",
                "--bind",
                "127.0.0.1",
                "--port",
                &port.to_string(),
            ])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null()),
    )
    .expect("the `rerun` CLI");
    wait_listening(port);
    let srv = Server::start(&[
        "--rate",
        "max",
        "--rerun-port",
        &port.to_string(),
        "--viewer-port",
        "0",
    ]);
    let info = srv.get("/api/info");
    assert_eq!(info["rerun_into_viewer"], true, "{info}");
    srv.wait_sim(2.0);
    // Save what the viewer holds: a second client connects to it and records.
    let got = dir.join("got.rrd");
    let saver = save_stream(port, &got);
    std::thread::sleep(Duration::from_secs(5));
    drop(saver);
    let (_, stats) = rerun_cli(&["rrd", "stats", got.to_str().unwrap()]);
    for entity in ["/figure/world/left", "/left/npg", "/left/muscles/force"] {
        assert!(
            stats.contains(entity),
            "the viewer got no {entity}: {stats}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A port held by something that is not a Rerun viewer (here a plain HTTP server) is
/// refused with an error that names it, instead of streaming into whatever listens.
#[test]
fn refuses_a_rerun_port_held_by_something_else() {
    let holder = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = holder.local_addr().unwrap().port();
    std::thread::spawn(move || {
        use std::io::{Read, Write};
        for mut c in holder.incoming().flatten() {
            let mut buf = [0u8; 4096];
            let _ = c.read(&mut buf);
            let _ = c.write_all(b"HTTP/1.1 404 Not Found\r\ncontent-length: 0\r\n\r\n");
        }
    });
    let mut child = Command::new(env!("CARGO_BIN_EXE_felis"))
        .args(["serve", "--bind", "127.0.0.1:0", "--viewer-port", "0"])
        .args(["--rerun-port", &port.to_string()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            panic!("felis serve took the port and served");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "served: {said}");
    assert!(
        said.contains(&format!("--rerun-port {port}")) && said.contains("not a Rerun viewer"),
        "{said}"
    );
}

/// `--rerun-chunk-ms` sets how long the live stream gathers rows into one chunk: a client
/// that saves the stream at rate 1 gets the 200 Hz traces in chunks of about 1 s (200 rows)
/// with 1000 ms, where the default 50 ms gives about 10 (what a software-rendered viewer
/// could not keep up with: docs/server.md, section Rerun).
#[test]
fn live_chunks_span_the_chunk_interval() {
    use rerun::dataframe::external::re_chunk_store::ChunkStore;
    use rerun::dataframe::{ChunkStoreConfig, StoreKind};
    let dir = temp_dir("chunk-ms");
    let port = free_port();
    let srv = Server::start(&[
        "--rerun-port",
        &port.to_string(),
        "--viewer-port",
        "0",
        "--rerun-chunk-ms",
        "1000",
    ]);
    wait_listening(port);
    let got = dir.join("got.rrd");
    let saver = save_stream(port, &got);
    let t0 = srv.get("/api/state")["t"].as_f64().unwrap();
    srv.wait_sim(t0 + 5.0);
    drop(saver);
    // Read the chunks as they were sent: no compaction on load.
    let mut file = std::fs::File::open(&got).unwrap();
    let stores =
        ChunkStore::from_rrd_reader(&ChunkStoreConfig::COMPACTION_DISABLED, &mut file).unwrap();
    let (_, store) = stores
        .iter()
        .find(|(id, _)| id.kind() == StoreKind::Recording)
        .expect("a recording store");
    let rows: Vec<usize> = store
        .iter_physical_chunks()
        .filter(|c| c.entity_path().to_string() == "/left/npg")
        .map(|c| c.num_rows())
        .collect();
    // The first and last chunk may be cut short by the client's connecting and leaving.
    let inner = &rows[1.min(rows.len())..rows.len().saturating_sub(1)];
    assert!(inner.len() >= 2, "chunks of /left/npg: {rows:?}");
    let mean = inner.iter().sum::<usize>() as f64 / inner.len() as f64;
    assert!(
        (120.0..=280.0).contains(&mean),
        "rows per chunk of /left/npg {mean:.0}, expected about 200: {rows:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_live_session_replays_from_its_command_log() {
    // Driven at full speed, so commands land at steps nobody chose; the log says which.
    let srv = Server::start(&["--rate", "max", "--rerun-port", "0"]);
    srv.wait_sim(2.5);
    srv.ok("PUT", "/api/psi", json!({"psi": 0.35, "ramp_s": 0.8}));
    srv.wait_sim(srv.get("/api/state")["t"].as_f64().unwrap() + 1.0);
    srv.ok(
        "POST",
        "/api/perturb",
        json!({"body": "pelvis", "impulse": [0.25, 0.05]}),
    );
    srv.ok("PUT", "/api/rate", json!({"rate": 3}));
    srv.ok(
        "POST",
        "/api/perturb",
        json!({"body": "spine", "force": [-3.0, 0.0], "duration_s": 0.3}),
    );
    srv.ok("POST", "/api/first-step", json!({"leg": "right"}));
    srv.ok("PUT", "/api/rate", json!({"rate": "max"}));
    // The evoked step and the pushes may make it fall (commands land where they land):
    // a fall is a state that replays too. Past the metrics' 5 s warm-up by a few steps.
    let t = srv.get("/api/state")["t"].as_f64().unwrap();
    srv.wait_sim_or_fall((t + 2.0).max(8.5));
    srv.ok("POST", "/api/pause", json!({}));
    let state = srv.get("/api/state");
    let metrics = srv.get("/api/metrics");
    let session = srv.get("/api/session");
    let inputs = session["inputs"].as_array().unwrap();
    // The automatic first step, Psi, two pushes and the evoked step; rate and pause are no
    // inputs of the simulation.
    assert_eq!(inputs.len(), 5, "{session}");
    assert_eq!(inputs[0]["first_step"], "left");
    assert_eq!(session["params"], "physio-p10");

    let dir = temp_dir("session");
    let file = dir.join("session.json");
    std::fs::write(&file, session.to_string()).unwrap();
    let out = felis_json(&["run", "--experiment", file.to_str().unwrap(), "--json"]);
    let run = &out["runs"][0];
    assert_eq!(run["steps_simulated"], state["step"], "{run}");
    assert_eq!(run["fallen"], state["fallen"]);
    // The same gait, bit for bit: every figure of both legs, the speed and the lag.
    for key in ["speed_m_s", "phase_lag", "legs"] {
        assert_eq!(run[key], metrics[key], "{key}");
    }
    assert!(metrics["legs"]["left"]["steps"].as_u64().unwrap() >= 3);

    // A reset starts a new session, of the set it runs; before a step there is nothing
    // to replay.
    srv.ok("POST", "/api/reset", json!({"params": "tuned"}));
    let (status, e) = srv.call("GET", "/api/session", None);
    assert_eq!(status, 409, "{e}");
    assert_eq!(srv.get("/api/params")["name"], "tuned");
    srv.ok("POST", "/api/resume", json!({}));
    srv.wait_sim(0.5);
    let s = srv.get("/api/session");
    assert_eq!(s["params"], "tuned");
    assert_eq!(s["inputs"].as_array().unwrap().len(), 1, "{s}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A Parquet table's schema and every row, as one batch.
fn read_parquet(p: &std::path::Path) -> (arrow_schema::SchemaRef, arrow_array::RecordBatch) {
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(p).unwrap()).unwrap();
    let schema = b.schema().clone();
    let mut batches = b.with_batch_size(1 << 20).build().unwrap();
    (schema, batches.next().unwrap().unwrap())
}

/// A table's column by name, as its Arrow array type.
fn column<A: Clone + 'static>(b: &arrow_array::RecordBatch, name: &str) -> A {
    b.column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"))
        .as_any()
        .downcast_ref::<A>()
        .unwrap_or_else(|| panic!("{name}: another type"))
        .clone()
}

/// `felis export`: a recording's traces as the same table `felis run --trace` writes for
/// the same run, value for value (the recording's time to the nanosecond).
#[test]
fn a_recording_exports_to_the_trace_table_of_the_same_run() {
    use arrow_array::{Float64Array, UInt64Array};
    let dir = temp_dir("export");
    let (rrd, exported, traced, recorded) = (
        dir.join("walk.rrd"),
        dir.join("exported.parquet"),
        dir.join("traced.parquet"),
        dir.join("recorded.parquet"),
    );
    let run = [
        "--psi",
        "0.3",
        "--duration",
        "3",
        "--set",
        "sim.fall.stall_s=1.6",
    ];
    // The same trace options, and the same --trace table, in `record` as in `run`.
    let mut rec = vec!["record", "--neurons", "all", "--trace-hz", "500"];
    rec.extend(run);
    rec.extend(["--out", rrd.to_str().unwrap()]);
    rec.extend(["--trace", recorded.to_str().unwrap()]);
    let r = felis(&rec);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = felis(&[
        "export",
        rrd.to_str().unwrap(),
        "--out",
        exported.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let mut tr = vec!["run", "--trace-hz", "500", "--neurons", "all"];
    tr.extend(run);
    tr.extend(["--trace", traced.to_str().unwrap()]);
    let r = felis(&tr);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let ((se, e), (st, t)) = (read_parquet(&exported), read_parquet(&traced));
    let (sr, rt) = read_parquet(&recorded);
    // The same columns with the same units, every neuron included.
    let names = |s: &arrow_schema::Schema| -> Vec<(String, String)> {
        s.fields()
            .iter()
            .map(|f| (f.name().clone(), f.metadata()["unit"].clone()))
            .collect()
    };
    assert_eq!(names(&se), names(&st));
    assert_eq!(names(&sr), names(&st));
    assert_eq!(se.fields().len(), 5 + 2 * 45 + 2 * 71);
    // 3 s at 500 Hz from t = 0, in all three; each exported row equals the trace's row
    // of the same step.
    assert_eq!(
        (e.num_rows(), t.num_rows(), rt.num_rows()),
        (1501, 1501, 1501)
    );
    assert_eq!(rt.columns(), t.columns());
    let (es, ts): (UInt64Array, UInt64Array) = (column(&e, "step"), column(&t, "step"));
    let row_of: std::collections::HashMap<u64, usize> =
        (0..ts.len()).map(|i| (ts.value(i), i)).collect();
    let mut compared = 0;
    for i in 0..es.len() {
        let j = row_of[&es.value(i)];
        for f in se.fields().iter().filter(|f| f.name() != "step") {
            let (a, b): (Float64Array, Float64Array) = (column(&e, f.name()), column(&t, f.name()));
            let tol = if f.name() == "t" { 1e-9 } else { 0.0 };
            assert!(
                (a.value(i) - b.value(j)).abs() <= tol,
                "{} at step {}: {} vs {}",
                f.name(),
                es.value(i),
                a.value(i),
                b.value(j)
            );
            compared += 1;
        }
    }
    assert!(compared > 1500 * 200, "{compared}");
    // The recording says what made it, and the table which recording it came from.
    let provenance: Value = serde_json::from_str(&se.metadata()["felis_provenance"]).unwrap();
    assert_eq!(provenance["recording"], rrd.to_str().unwrap());
    let traced_by: Value = serde_json::from_str(&st.metadata()["felis_provenance"]).unwrap();
    assert_eq!(provenance["params"], traced_by["params"]);
    assert_eq!(provenance["params_hash"], traced_by["params_hash"]);
    assert!(provenance["recorded_by"]
        .as_str()
        .unwrap()
        .contains("record"));
    // A rate that is not a whole number of steps is refused, naming the option.
    let mut odd = vec!["run", "--trace-hz", "300", "--trace", "x.csv"];
    odd.extend(run);
    let r = felis(&odd);
    assert!(!r.status.success());
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("--trace-hz 300"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    // Not a recording: a clear error naming the file.
    let r = felis(&["export", traced.to_str().unwrap(), "--out", "x.csv"]);
    assert!(!r.status.success());
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("traced.parquet"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn traces_and_steps_as_tables_agree_with_the_run() {
    use arrow_array::{Float64Array, StringArray, UInt64Array};
    let dir = temp_dir("tables");
    let (trace, steps, steps_csv) = (
        dir.join("walk.parquet"),
        dir.join("steps.parquet"),
        dir.join("steps.csv"),
    );
    let run = felis_json(&[
        "run",
        "--psi",
        "0.25",
        "--duration",
        "30",
        "--json",
        "--trace",
        trace.to_str().unwrap(),
        "--steps",
        steps.to_str().unwrap(),
    ]);
    // A 30 s trace at the default 200 Hz: a row at t = 0 and every 5 ms after, evenly
    // (20 steps of 0.25 ms apart), every channel named, each with its unit in the field's
    // metadata.
    let (schema, t) = read_parquet(&trace);
    assert_eq!(t.num_rows(), 6001);
    let (time, step): (Float64Array, UInt64Array) = (column(&t, "t"), column(&t, "step"));
    assert_eq!((time.value(0), step.value(0)), (0.0, 0));
    for i in 1..t.num_rows() {
        assert_eq!(step.value(i) - step.value(i - 1), 20, "row {i}");
        assert!((time.value(i) - 0.005 * i as f64).abs() < 1e-9, "row {i}");
    }
    let unit = |name: &str| schema.field_with_name(name).unwrap().metadata()["unit"].clone();
    assert_eq!(unit("t"), "s");
    assert_eq!(unit("support_x"), "m");
    assert_eq!(unit("left/muscles/force/VL"), "N");
    assert_eq!(unit("right/joints/angle/knee"), "deg");
    assert_eq!(unit("left/ground_force/normal"), "N");
    // What made it: the same provenance as the run's JSON.
    let provenance: Value = serde_json::from_str(&schema.metadata()["felis_provenance"]).unwrap();
    assert_eq!(provenance, run["provenance"]);
    // The channels, and each leg's 14 NPG neurons (--neurons npg, the default).
    assert_eq!(
        schema.fields().len(),
        5 + 2 * 45 + 2 * 14,
        "{:?}",
        schema.fields().iter().map(|f| f.name()).collect::<Vec<_>>()
    );
    let (time, x): (Float64Array, Float64Array) = (column(&t, "t"), column(&t, "support_x"));
    let steps_col: UInt64Array = column(&t, "step");
    assert_eq!(
        steps_col.value(t.num_rows() - 1),
        run["steps_simulated"].as_u64().unwrap()
    );
    // The run's speed from the trace's support positions over its window (5 s on).
    let at = |ts: f64| {
        (0..time.len())
            .find(|&i| time.value(i) >= ts - 1e-9)
            .unwrap()
    };
    let (i0, i1) = (at(5.0), time.len() - 1);
    let speed = (x.value(i1) - x.value(i0)) / (time.value(i1) - time.value(i0));
    let want = run["speed_m_s"].as_f64().unwrap();
    assert!(
        (speed - want).abs() < 1e-3 * want,
        "trace {speed} vs run {want}"
    );
    // The steps table: the run's per-leg means are those of the steps not marked warm-up
    // (that ended within the run).
    let (_, s) = read_parquet(&steps);
    let leg: StringArray = column(&s, "leg");
    let warmup: arrow_array::BooleanArray = column(&s, "warmup");
    assert!(warmup.value(0) && !warmup.value(s.num_rows() - 1));
    let (start, stance, period): (Float64Array, Float64Array, Float64Array) = (
        column(&s, "t_start"),
        column(&s, "stance"),
        column(&s, "period"),
    );
    for i in 0..s.num_rows() {
        assert_eq!(warmup.value(i), start.value(i) < 5.0, "step {i}");
    }
    for l in ["left", "right"] {
        let within: Vec<usize> = (0..s.num_rows())
            .filter(|&i| {
                leg.value(i) == l && !warmup.value(i) && start.value(i) + period.value(i) <= 30.0
            })
            .collect();
        let summary = &run["legs"][l];
        assert_eq!(
            within.len() as u64,
            summary["steps"].as_u64().unwrap(),
            "{l}"
        );
        let mean = within.iter().map(|&i| stance.value(i)).sum::<f64>() / within.len() as f64;
        let want = summary["stance_s"].as_f64().unwrap();
        assert!((mean - want).abs() < 1e-12, "{l} stance {mean} vs {want}");
    }
    // The same steps as CSV, with a header of the column names, and beside it the sidecar
    // with each column's unit and the provenance.
    let r = felis(&[
        "run",
        "--psi",
        "0.25",
        "--duration",
        "30",
        "--steps",
        steps_csv.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let text = std::fs::read_to_string(&steps_csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "leg,t_start,warmup,stance,swing,period,duty,aep,pep,lift_delay,clearance,speed"
    );
    assert_eq!(lines.count(), s.num_rows());
    let side: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("steps.csv.json")).unwrap())
            .unwrap();
    assert_eq!(
        side["columns"][1],
        serde_json::json!({"name": "t_start", "unit": "s"})
    );
    assert_eq!(side["columns"][11]["unit"], "m/s");
    assert_eq!(
        side["metadata"]["felis_provenance"]["params"],
        run["provenance"]["params"]
    );
    assert_eq!(
        side["metadata"]["felis_provenance"]["params_hash"],
        run["provenance"]["params_hash"]
    );
    // A file of another kind is refused, naming it.
    let r = felis(&[
        "run",
        "--duration",
        "1",
        "--trace",
        dir.join("x.txt").to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains(".csv or a .parquet"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn set_overrides_a_value_and_refuses_bad_ones_by_path() {
    let base = [
        "run",
        "--psi",
        "0.25",
        "--duration",
        "6",
        "--warmup",
        "2",
        "--json",
    ];
    let plain = felis_json(&base);
    // A weaker hip extensor: the run changes, and its output says why.
    let set = "body.muscles.PB.fmax=60";
    let weak = felis_json(&[&base[..], &["--set", set]].concat());
    assert_eq!(weak["provenance"]["set"], json!([set]));
    assert_eq!(weak["params"], "physio-p10+set");
    assert_eq!(plain["provenance"]["set"], json!([]));
    assert_ne!(
        weak["provenance"]["params_hash"],
        plain["provenance"]["params_hash"]
    );
    assert!(weak["provenance"]["command_line"].to_string().contains(set));
    assert_ne!(weak["speed_m_s"], plain["speed_m_s"]);
    // Unknown paths, values the loader refuses and malformed overrides: errors naming
    // the path.
    for (arg, named) in [
        ("body.muscles.PB.fmaxx=60", "body.muscles.PB.fmaxx"),
        ("body.muscles.PB.fmax=-5", "body.muscles.PB.fmax"),
        ("body.muscles.PB.fmax=strong", "body.muscles.PB.fmax"),
        ("body.muscles.PB.fmax", "body.muscles.PB.fmax"),
        ("sim.dt_ms=0", "sim.dt_ms"),
    ] {
        let r = felis(&[&base[..], &["--set", arg]].concat());
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{arg} accepted");
        assert!(err.contains(named), "{arg}: {err}");
    }
}

#[test]
fn the_python_example_runs() {
    // docs/examples/felis_from_python.py: the REST API and the event stream of a live
    // server, a headless sweep, and a run's Parquet tables in pandas into a plot (pandas,
    // pyarrow and matplotlib from pip; .ci/run installs them).
    let dir = temp_dir("python");
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/examples/felis_from_python.py"
    );
    let out = Command::new("python3")
        .args([script, "--felis", env!("CARGO_BIN_EXE_felis"), "--out"])
        .arg(&dir)
        .output()
        .expect("python3");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for part in [
        "live: Psi 0.35 from step",
        "sweep: Psi 0.40",
        "tables: 2001 trace rows",
    ] {
        assert!(text.contains(part), "{part} missing from:\n{text}");
    }
    // The session it saved replays, and the plot is a PNG.
    let session = dir.join("session.json");
    felis_json(&["run", "--experiment", session.to_str().unwrap(), "--json"]);
    let png = std::fs::read(dir.join("walk.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_grid_sweep_runs_every_point_and_equals_single_runs() {
    let common = ["--duration", "3", "--warmup", "1"];
    let sweep = |extra: &[&str]| {
        felis(
            &[
                &[
                    "sweep",
                    "--psi",
                    "0.2:0.3:0.1",
                    "--grid",
                    "body.muscles.PB.fmax=80:100:20",
                ][..],
                &common,
                extra,
            ]
            .concat(),
        )
    };
    let r = sweep(&["--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let runs: Value = serde_json::from_slice(&r.stdout).unwrap();
    let runs = runs.as_array().unwrap();
    assert_eq!(runs.len(), 4);
    // Each point equals the single run with the same Psi and override, bit for bit.
    for run in runs {
        let psi = run["psi"].as_f64().unwrap().to_string();
        let set = run["provenance"]["set"][0].as_str().unwrap().to_string();
        assert!(set.starts_with("body.muscles.PB.fmax="), "{run}");
        let single = felis_json(
            &[
                &["run", "--psi", &psi, "--set", &set, "--json"][..],
                &common,
            ]
            .concat(),
        );
        assert_eq!(single["speed_m_s"], run["speed_m_s"], "{psi} {set}");
        assert_eq!(single["legs"], run["legs"], "{psi} {set}");
    }
    // Line mode: one JSON object per finished run, nothing else on stdout; each names its
    // grid point as a value, and --out writes the results table with it as a column.
    let dir = temp_dir("sweep-out");
    let (csv, parquet) = (dir.join("runs.csv"), dir.join("runs.parquet"));
    let r = sweep(&["--lines", "--out", parquet.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&r.stdout);
    assert_eq!(text.lines().count(), 4, "{text}");
    // (Lines come as the runs finish: the points in any order, each once.)
    let point = |r: &Value| {
        (
            r["psi"].to_string(),
            r["grid"]["body.muscles.PB.fmax"].to_string(),
        )
    };
    let mut from_lines: Vec<_> = text
        .lines()
        .map(|l| point(&serde_json::from_str(l).unwrap()))
        .collect();
    let mut from_runs: Vec<_> = runs.iter().map(point).collect();
    from_lines.sort();
    from_runs.sort();
    assert_eq!(from_lines, from_runs);
    from_runs.dedup();
    assert_eq!(from_runs.len(), 4);
    assert!(
        from_runs.iter().all(|(_, f)| f == "80.0" || f == "100.0"),
        "{from_runs:?}"
    );
    let (schema, t) = read_parquet(&parquet);
    assert_eq!(t.num_rows(), 4);
    let (psi, fmax, speed, stance): (
        arrow_array::Float64Array,
        arrow_array::Float64Array,
        arrow_array::Float64Array,
        arrow_array::Float64Array,
    ) = (
        column(&t, "psi"),
        column(&t, "body.muscles.PB.fmax"),
        column(&t, "speed_m_s"),
        column(&t, "left/stance_s"),
    );
    for (i, run) in runs.iter().enumerate() {
        assert_eq!(psi.value(i), run["psi"].as_f64().unwrap());
        assert_eq!(
            fmax.value(i),
            run["grid"]["body.muscles.PB.fmax"].as_f64().unwrap()
        );
        assert_eq!(speed.value(i), run["speed_m_s"].as_f64().unwrap());
        assert_eq!(
            stance.value(i),
            run["legs"]["left"]["stance_s"].as_f64().unwrap()
        );
    }
    let sd: arrow_array::Float64Array = column(&t, "left/stance_s_sd");
    assert_eq!(
        sd.value(0),
        runs[0]["legs"]["left"]["sd"]["stance_s"].as_f64().unwrap()
    );
    assert_eq!(
        schema.field_with_name("speed_m_s").unwrap().metadata()["unit"],
        "m/s"
    );
    let provenance: Value = serde_json::from_str(&schema.metadata()["felis_provenance"]).unwrap();
    assert_eq!(
        provenance["params_hash"],
        runs[0]["provenance"]["params_hash"]
    );
    assert_eq!(provenance["grid"][0], "body.muscles.PB.fmax=80:100:20");
    let r = sweep(&["--json", "--out", csv.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(
        text.starts_with("psi,body.muscles.PB.fmax,speed_m_s,phase_lag,fallen,"),
        "{text}"
    );
    assert_eq!(text.lines().count(), 5);
    let _ = std::fs::remove_dir_all(&dir);
    // A path that does not exist, or a value the loader refuses: named, before any run.
    for (grid, named) in [
        ("body.muscles.PB.fmaxx=80:100:20", "body.muscles.PB.fmaxx"),
        ("body.muscles.PB.fmax=-10:10:20", "body.muscles.PB.fmax"),
        ("body.muscles.PB.fmax=100:80:20", "body.muscles.PB.fmax"),
    ] {
        let r = felis(
            &[
                &["sweep", "--psi", "0.2:0.2:0.1", "--grid", grid][..],
                &common,
            ]
            .concat(),
        );
        assert!(!r.status.success(), "{grid} accepted");
        assert!(String::from_utf8_lossy(&r.stderr).contains(named), "{grid}");
    }
}

/// A taken HTTP port is refused before anything starts: one line naming the port and its
/// holder (another Felis server, or another program), nothing printed before it.
#[test]
fn a_taken_port_is_named_with_its_holder() {
    // A Felis server with a Rerun stream, and a port this test holds itself.
    let rerun_port = free_port();
    let srv = Server::start(&[
        "--rerun-port",
        &rerun_port.to_string(),
        "--viewer-port",
        "0",
    ]);
    let other = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let other_port = other.local_addr().unwrap().port();
    let other_addr = format!("127.0.0.1:{other_port}");
    let this = format!("(pid {})", std::process::id());
    let felis_addr = srv.base.strip_prefix("http://").unwrap().to_string();
    let (rerun, viewer) = (rerun_port.to_string(), other_port.to_string());
    let free = free_port().to_string();
    for (args, said) in [
        (
            vec!["--bind", &felis_addr, "--rerun-port", "0"],
            format!("--bind {felis_addr}: the port is taken, by another Felis server"),
        ),
        (
            vec!["--bind", &other_addr, "--rerun-port", "0"],
            format!("--bind {other_addr}: the port is taken, by "),
        ),
        // Another Felis server's Rerun stream is not joined (it answers as a viewer does).
        (
            vec!["--bind", "127.0.0.1:0", "--rerun-port", &rerun],
            format!("--rerun-port {rerun}: the port is held by another Felis server (felis, pid"),
        ),
        // A hosted viewer that cannot have its port is an error, not a silent null.
        (
            vec![
                "--bind",
                "127.0.0.1:0",
                "--rerun-port",
                &free,
                "--viewer-port",
                &viewer,
            ],
            format!("--viewer-port {viewer}: the port is taken, by "),
        ),
    ] {
        // Each must be refused at start-up: a server that starts instead would run on, so
        // it is given 30 s and then stopped, which fails the test rather than hangs it.
        let mut child = Command::new(env!("CARGO_BIN_EXE_felis"))
            .arg("serve")
            .args(&args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let started = std::time::Instant::now();
        while child.try_wait().unwrap().is_none() {
            if started.elapsed() > std::time::Duration::from_secs(30) {
                child.kill().unwrap();
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        let r = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{args:?} was not refused: {err}");
        assert!(
            r.stdout.is_empty(),
            "{}",
            String::from_utf8_lossy(&r.stdout)
        );
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(&said), "{args:?}: {err}");
        // This test's own socket is named with its process.
        if args.contains(&other_addr.as_str()) || args.contains(&viewer.as_str()) {
            assert!(err.contains(&this), "{args:?}: {err}");
        }
    }
    drop(other);
}

/// A user error is one line naming the option, with no backtrace even when RUST_BACKTRACE
/// asks for one; a negative number is read as the option's value, not as a flag.
#[test]
fn user_errors_are_one_line_and_negative_numbers_are_values() {
    for (args, named) in [
        (&["run", "--psi", "-0.1", "--duration", "1"][..], "--psi"),
        // A warm-up at or past the duration leaves nothing to measure.
        (
            &["run", "--warmup", "5", "--duration", "5"][..],
            "--warmup 5 s",
        ),
        (
            &["run", "--params", "no-such-set", "--duration", "1"][..],
            "no-such-set",
        ),
        // Tables are of one run: a sweep's experiment is named as the reason.
        (
            &["run", "--experiment", "sweep", "--trace", "x.csv"][..],
            "--experiment sweep holds 11 runs",
        ),
        (
            &["sweep", "--psi", "0.1", "--duration", "6", "--out", "x.txt"][..],
            "--out x.txt",
        ),
        // A --grid path is reported as --grid (it was a --set error).
        (
            &[
                "sweep",
                "--psi",
                "0.1",
                "--duration",
                "1",
                "--grid",
                "body.nope=1:2:1",
            ][..],
            "--grid body.nope",
        ),
    ] {
        let r = Command::new(env!("CARGO_BIN_EXE_felis"))
            .args(args)
            .env("RUST_BACKTRACE", "1")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.starts_with("felis: ") && err.contains(named),
            "{args:?}: {err}"
        );
        assert!(!err.contains("backtrace"), "{args:?}: {err}");
    }
}

/// A run in which no step completes after the warm-up has no gait figures: null in JSON
/// (not 0), "-" in the table, and a line that says why.
#[test]
fn a_run_without_steps_has_null_figures_and_says_why() {
    let run = ["run", "--duration", "6", "--first-step-at", "5.9"];
    let r = felis_json(&[&run[..], &["--json"]].concat());
    assert_eq!(r["legs"]["left"]["steps"], 0, "{r}");
    assert!(r["speed_m_s"].is_null(), "{r}");
    assert!(r["legs"]["left"]["stance_s"].is_null(), "{r}");
    assert!(r["legs"]["right"]["duty"].is_null(), "{r}");
    assert!(
        r["no_figures"]
            .as_str()
            .unwrap()
            .contains("no step of either leg"),
        "{r}"
    );
    let out = felis(&run);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    assert!(text.contains("no figures: no step of either leg"), "{text}");
    assert!(!text.contains("0.000"), "{text}");
    // A walking run has figures and no such note.
    let walk = felis_json(&["run", "--duration", "8", "--json"]);
    assert!(walk["speed_m_s"].as_f64().unwrap() > 0.1);
    assert!(walk.get("no_figures").is_none());
}

/// FNV-1a (64 bit) of a text, as `felis` fingerprints a parameter set (its JSON).
fn fnv1a(text: &str) -> String {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in text.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x100000001b3);
    }
    format!("{h:016x}")
}

/// `GET /api/params`' text as sent (its hash is of the set's own serialisation).
fn params_text(srv: &Server) -> String {
    ureq::get(&format!("{}/api/params", srv.base))
        .call()
        .unwrap()
        .into_string()
        .unwrap()
}

/// A reset chooses the set and overrides values by path, as `--set` does; the state names
/// the running set, its hash (the provenance's) and its overrides; a bad override is
/// refused naming it (`set[i]`), and the run goes on unchanged.
#[test]
fn a_reset_sets_values_by_path_and_the_state_names_the_set() {
    // Started with an override on the command line: the state says so, with the hash
    // `felis run` gives the same set.
    let cli = "body.muscles.PB.fmax=60";
    let srv = Server::start(&["--rerun-port", "0", "--set", cli]);
    let run = felis_json(&[
        "run",
        "--duration",
        "0.2",
        "--warmup",
        "0",
        "--set",
        cli,
        "--json",
    ]);
    let s = srv.get("/api/state");
    assert_eq!(s["params"], "physio-p10+set");
    assert_eq!(s["params_base"], "physio-p10");
    assert_eq!(s["set"], json!([cli]));
    assert_eq!(s["params_hash"], run["provenance"]["params_hash"], "{run}");
    assert_eq!(s["params_hash"].as_str(), Some(&*fnv1a(&params_text(&srv))));
    // The same override by a reset is the same set, with the same hash.
    srv.ok("POST", "/api/reset", json!({"params": "tuned"}));
    srv.ok(
        "POST",
        "/api/reset",
        json!({"params": "physio-p10", "set": [cli]}),
    );
    assert_eq!(
        srv.get("/api/state")["params_hash"],
        run["provenance"]["params_hash"]
    );

    // Another set, with two overrides: the last of a path takes.
    srv.ok("POST", "/api/reset", json!({"params": "tuned"}));
    let was = srv.get("/api/params")["body"]["muscles"]["PB"]["fmax"]["value"]
        .as_f64()
        .unwrap();
    let set = json!(["body.muscles.PB.fmax = 61", "body.muscles.PB.fmax=62.5"]);
    srv.ok("POST", "/api/reset", json!({"params": "tuned", "set": set}));
    let text = params_text(&srv);
    let p: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(p["name"], "tuned+set");
    let fmax = &p["body"]["muscles"]["PB"]["fmax"];
    assert_eq!(fmax["value"], 62.5, "{fmax}");
    assert_eq!(
        fmax["ref"],
        format!("an override PATH=VALUE (--set or POST /api/reset's set) (was {was})"),
        "{fmax}"
    );
    let s = srv.get("/api/state");
    assert_eq!(s["params"], "tuned+set");
    assert_eq!(s["params_base"], "tuned");
    assert_eq!(s["set"], set);
    let hash = s["params_hash"].clone();
    assert_eq!(hash.as_str(), Some(&*fnv1a(&text)));
    assert!(s["t"].as_f64().unwrap() < 1.0, "a new run: {s}");

    // Overrides alone replace the running set's, on the same set (they do not pile up).
    srv.ok(
        "POST",
        "/api/reset",
        json!({"set": ["body.muscles.PB.fmax=63"]}),
    );
    let s = srv.get("/api/state");
    assert_eq!(s["params"], "tuned+set");
    assert_eq!(s["params_base"], "tuned");
    assert_eq!(s["set"], json!(["body.muscles.PB.fmax=63"]));
    assert_eq!(
        srv.get("/api/params")["body"]["muscles"]["PB"]["fmax"]["value"],
        63.0
    );
    // An empty list clears them; a reset without fields restarts the set as it runs.
    srv.ok("POST", "/api/reset", json!({"set": []}));
    let s = srv.get("/api/state");
    assert_eq!((&s["params"], &s["set"]), (&json!("tuned"), &json!([])));
    srv.ok("POST", "/api/reset", json!({"params": "tuned", "set": set}));
    srv.ok("POST", "/api/reset", json!({}));
    let s = srv.get("/api/state");
    assert_eq!((&s["params_hash"], &s["set"]), (&hash, &set));

    // Refused, naming the override; the run goes on with its set.
    let long = format!("body.muscles.PB.fmax={}", "1".repeat(300));
    let too_many: Vec<String> = (0..65).map(|_| "body.muscles.PB.fmax=60".into()).collect();
    for (body, field, says) in [
        (
            json!({"set": ["body.muscles.PB.fmaxx=60"]}),
            "set[0]",
            "no such parameter",
        ),
        (
            json!({"params": "spec", "set": ["body.muscles.PB.fmax=60", "body.muscles.PB.fmax"]}),
            "set[1]",
            "expected PATH=VALUE",
        ),
        (
            json!({"set": ["body.muscles.PB.fmax=strong"]}),
            "set[0]",
            "not a number",
        ),
        (
            json!({"set": ["body.muscles.PB.fmax=60", "body.muscles.PB.fmax=-5"]}),
            "set[1]",
            "body.muscles.PB.fmax",
        ),
        (
            json!({"set": ["sim.solver_iterations=100"]}),
            "set[0]",
            "for the live loop",
        ),
        (json!({"set": [long]}), "set[0]", "at most 256 characters"),
        (json!({"set": too_many}), "set", "at most 64 overrides"),
        (json!({"set": [7]}), "set[0]", "expected a string"),
    ] {
        let (status, e) = srv.call("POST", "/api/reset", Some(&body.to_string()));
        assert_eq!(status, 422, "{body}: {e}");
        assert_eq!(e["field"], field, "{body}: {e}");
        assert!(e["error"].as_str().unwrap().contains(says), "{body}: {e}");
    }
    let s = srv.get("/api/state");
    assert_eq!((&s["params_hash"], &s["set"]), (&hash, &set));

    // The embedded sets, for a client to choose from.
    let sets = srv.get("/api/sets");
    assert_eq!(sets["default"], "physio-p10");
    let names: Vec<&str> = sets["sets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            assert!(!s["description"].as_str().unwrap().is_empty(), "{s}");
            s["name"].as_str().unwrap()
        })
        .collect();
    for name in ["physio-p10", "tuned", "spec", "cat-leg"] {
        assert!(names.contains(&name), "{names:?}");
    }
}

/// Progress bars draw on a terminal (a pseudo-terminal from util-linux's `script`, as a
/// user's shell gives) and stay out of a pipe, where they would garble logs: the simulated
/// seconds of `run`, the pushes and Psi steps of `robustness` (as `accept` counts them).
#[test]
fn progress_draws_on_a_terminal_and_not_into_a_pipe() {
    let bin = env!("CARGO_BIN_EXE_felis");
    let on_terminal = |args: &str| {
        let o = Command::new("script")
            .args(["-qefc", &format!("{bin} {args}"), "/dev/null"])
            .output()
            .expect("util-linux's script");
        assert!(o.status.success(), "{args}");
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let run = "run --psi 0.2 --duration 6 --warmup 1";
    let scan =
        "robustness --psi 0.3 --phases 1 --impulses 0.5 --psi-steps 0.05,0.25 --psi-step-phases 1";
    let shown = on_terminal(run);
    assert!(shown.contains("/6 simulated s"), "{shown}");
    let shown = on_terminal(scan);
    assert!(
        shown.contains("pushes") && shown.contains("4/4") && shown.contains("Psi steps"),
        "{shown}"
    );
    for args in [run, scan] {
        let r = felis(&args.split(' ').collect::<Vec<_>>());
        assert!(r.status.success(), "{args}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(
            !err.contains("simulated s") && !err.contains("left)"),
            "{err}"
        );
    }
}
