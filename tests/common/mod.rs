//! What the end-to-end tests share: the real `felis serve` on an ephemeral loopback
//! port, HTTP calls, temporary folders, and the real `rerun` CLI.
#![allow(dead_code)] // each test file uses a part

pub mod browser;

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub struct Server {
    pub child: Child,
    pub base: String,
}

impl Server {
    /// On an ephemeral loopback port.
    pub fn start(args: &[&str]) -> Self {
        Self::start_on("127.0.0.1:0", args)
    }

    /// On a given address (a fixed port lets a restarted server come back on it).
    pub fn start_on(bind: &str, args: &[&str]) -> Self {
        Self::spawn(bind, args, Stdio::inherit())
    }

    /// On an ephemeral loopback port, its stderr written to `stderr`.
    pub fn start_logging(args: &[&str], stderr: &std::path::Path) -> Self {
        let file = std::fs::File::create(stderr).expect("a file for stderr");
        Self::spawn("127.0.0.1:0", args, file.into())
    }

    fn spawn(bind: &str, args: &[&str], stderr: Stdio) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_felis"))
            .args(["serve", "--bind", bind])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("start felis serve");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let base = line
            .trim()
            .strip_prefix("felis: listening on ")
            .unwrap_or_else(|| panic!("unexpected first line: {line:?}"))
            .to_string();
        Server { child, base }
    }

    pub fn call(&self, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
        let req =
            ureq::request(method, &format!("{}{path}", self.base)).timeout(Duration::from_secs(10));
        // A request that changes state says it is JSON, bodyless or not (the server
        // refuses any other, as it would a cross-site form post).
        let res = match body {
            Some(b) => req.set("Content-Type", "application/json").send_string(b),
            None if method != "GET" && method != "HEAD" => {
                req.set("Content-Type", "application/json").call()
            }
            None => req.call(),
        };
        let resp = match res {
            Ok(r) => r,
            Err(ureq::Error::Status(_, r)) => r,
            Err(e) => panic!("{method} {path}: {e}"),
        };
        let status = resp.status();
        let text = resp.into_string().unwrap();
        let v = serde_json::from_str(&text)
            .unwrap_or_else(|_| panic!("{method} {path}: not JSON: {text}"));
        (status, v)
    }

    pub fn get(&self, path: &str) -> Value {
        let (s, v) = self.call("GET", path, None);
        assert_eq!(s, 200, "GET {path}: {v}");
        v
    }

    pub fn ok(&self, method: &str, path: &str, body: Value) -> Value {
        let (s, v) = self.call(method, path, Some(&body.to_string()));
        assert_eq!(s, 200, "{method} {path} {body}: {v}");
        v
    }

    /// Wait until simulated time passes `t` (s).
    pub fn wait_sim(&self, t: f64) -> Value {
        self.wait_until(t, false)
    }

    /// Wait until simulated time passes `t` (s) or the model has fallen.
    pub fn wait_sim_or_fall(&self, t: f64) -> Value {
        self.wait_until(t, true)
    }

    fn wait_until(&self, t: f64, or_fall: bool) -> Value {
        let start = Instant::now();
        loop {
            let s = self.get("/api/state");
            if s["t"].as_f64().unwrap() >= t || (or_fall && s["fallen"] == true) {
                return s;
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "simulation stalled at {s}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Mean forward speed over the next `secs` simulated seconds.
    pub fn speed_over(&self, secs: f64) -> f64 {
        let a = self.get("/api/state");
        let b = self.wait_sim(a["t"].as_f64().unwrap() + secs);
        (b["support_x"].as_f64().unwrap() - a["support_x"].as_f64().unwrap())
            / (b["t"].as_f64().unwrap() - a["t"].as_f64().unwrap())
    }
}

impl Drop for Server {
    /// SIGTERM, then SIGKILL if the server has not ended within 10 s: a failed test must
    /// not hang on a server that no longer ends by itself.
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .arg(self.child.id().to_string())
            .status();
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        eprintln!("felis serve did not end within 10 s of SIGTERM: killed");
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A child process in its own process group, the whole group stopped when dropped (SIGTERM,
/// as Ctrl-C would): the pip `rerun` command is a Python wrapper around the real binary,
/// and chromedriver starts Chromium, so killing the child alone would leave them running.
pub struct Proc(Child);

impl Proc {
    pub fn spawn(cmd: &mut Command) -> std::io::Result<Self> {
        use std::os::unix::process::CommandExt;
        cmd.process_group(0).spawn().map(Proc)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["--", &format!("-{}", self.0.id())])
            .status();
        let _ = self.0.wait();
    }
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("felis-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn rerun_cli(args: &[&str]) -> (bool, String) {
    let out = Command::new("rerun")
        .args(args)
        .output()
        .expect("the `rerun` CLI (pip install rerun-sdk==0.36.3) must be on PATH");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

pub fn verify(path: &std::path::Path) {
    let (ok, text) = rerun_cli(&["rrd", "verify", path.to_str().unwrap()]);
    // An empty or junk file passes with "0 files verified": require exactly one.
    assert!(
        ok && text.contains("1 file verified"),
        "rerun rrd verify {}: {text}",
        path.display()
    );
}

/// A tiny search space in `dir` (two free values, two 1.5 s runs): `felis tune` through
/// the real binary in a few seconds a generation.
pub fn tiny_space(dir: &std::path::Path) -> std::path::PathBuf {
    let space = dir.join("space.json");
    std::fs::write(
        &space,
        r#"{"base": "spec", "objective": {"psi": [0.1, 0.3], "duration_s": 1.5, "window_start_s": 0.5},
            "free": [{"path": "body.muscles.VL.fmax", "lo": 140, "hi": 370, "scale": "log"},
                     {"path": "body.joints.limits_deg.knee.extend", "lo": 45, "hi": 75}]}"#,
    )
    .unwrap();
    space
}

/// The event stream's `event` lines, read on a thread into a shared list.
pub fn collect_events(base: &str) -> std::sync::Arc<std::sync::Mutex<Vec<serde_json::Value>>> {
    use std::io::BufRead;
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let resp = ureq::get(&format!("{base}/api/stream")).call().unwrap();
    let into = seen.clone();
    std::thread::spawn(move || {
        let mut event = false;
        for line in std::io::BufReader::new(resp.into_reader()).lines() {
            let Ok(line) = line else { return };
            if let Some(data) = line.strip_prefix("data: ").filter(|_| event) {
                if let Ok(v) = serde_json::from_str(data) {
                    into.lock().unwrap().push(v);
                }
            }
            event = line == "event: event" || (event && !line.is_empty());
        }
    });
    seen
}

/// A resident-memory field of `/proc/<pid>/status` (kB).
pub fn rss_kb(pid: u32, field: &str) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or_else(|| panic!("no {field} in {status}"))
}

/// The peak resident memory (kB).
pub fn peak_rss_kb(pid: u32) -> u64 {
    rss_kb(pid, "VmHWM")
}
