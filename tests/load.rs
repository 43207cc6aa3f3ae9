//! The tests that judge the server's speed: its pacing at rate 1 under load and the
//! cost of a simulated second over a long run. They sit in their own test binary, which
//! cargo runs when no other test binary runs, and hold one lock, so neither shares the
//! machine's two cores with another test (beside the reliability tests a fresh-clone CI
//! saw the pacing 17.9 % behind real time).

mod common;
use common::*;
use serde_json::json;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

/// Held for the whole of each test: one at a time.
static ALONE: Mutex<()> = Mutex::new(());

fn alone() -> std::sync::MutexGuard<'static, ()> {
    // A test that failed holding it poisons it; the next still runs alone.
    ALONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// The soak, shortened for CI (the hour: `bash tests/soak_rerun_memory.sh 3600`, which
/// asserts the same): a server at rate max with a stream client and a writer changing Psi
/// and pushing once a second. Between 15 and 45 s of wall time (several hundred simulated
/// seconds) its resident memory grows by less than 1 MB, and a simulated second costs as
/// little CPU time at the end as in the beginning (at most 1/0.7 as much). A gait log that kept a support sample at 100 Hz grew about 3 MB per
/// 1,000 simulated seconds, and re-averaged it at every publication.
#[test]
fn memory_and_speed_stay_flat_while_the_loop_runs_on() {
    let _alone = alone();
    let srv = Server::start(&["--rate", "max", "--rerun-port", "0"]);
    let _stream = collect_events(&srv.base);
    let pid = srv.child.id();
    // The server's CPU time (user + system, in clock ticks): per simulated second it does
    // not depend on what else the machine runs, as its wall-clock speed does beside the
    // other tests of this binary.
    let cpu_ticks = || {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        let after_name = &stat[stat.rfind(')').unwrap() + 2..];
        let f: Vec<f64> = after_name
            .split(' ')
            .map(|x| x.parse().unwrap_or(0.0))
            .collect();
        // Fields 14 and 15 of proc(5), counted from the state (field 3).
        f[11] + f[12]
    };
    let t0 = std::time::Instant::now();
    let at = |wall_s: u64| {
        let mut i = 0u64;
        while t0.elapsed() < Duration::from_secs(wall_s) {
            let psi = if i.is_multiple_of(2) { 0.27 } else { 0.23 };
            srv.ok("PUT", "/api/psi", json!({"psi": psi, "ramp_s": 0.5}));
            srv.ok(
                "POST",
                "/api/perturb",
                json!({"body": "pelvis", "impulse": [0.02, 0.0]}),
            );
            i += 1;
            std::thread::sleep(Duration::from_secs(1));
        }
        (
            rss_kb(pid, "VmRSS"),
            srv.get("/api/state")["t"].as_f64().unwrap(),
            cpu_ticks(),
        )
    };
    let (_, t5, c5) = at(5);
    let (rss15, t15, c15) = at(15);
    let (_, t35, c35) = at(35);
    let (rss45, t45, c45) = at(45);
    let grew_kb = rss45 as i64 - rss15 as i64;
    // CPU ticks per simulated second, at the start and at the end.
    let (cost0, cost1) = ((c15 - c5) / (t15 - t5), (c45 - c35) / (t45 - t35));
    eprintln!(
        "soak: {:.0} simulated s in 40 s; RSS {rss15} -> {rss45} kB; {cost0:.2} -> {cost1:.2} CPU ticks per simulated s",
        t45 - t5
    );
    assert!(t45 - t15 > 100.0, "only {:.0} simulated s", t45 - t15);
    assert!(
        grew_kb < 1024,
        "resident memory grew {grew_kb} kB over {:.0} simulated s",
        t45 - t15
    );
    // The same bound as a speed 0.7 as fast: a simulated second costs at most 1/0.7 more.
    assert!(
        cost1 * 0.7 < cost0,
        "the loop slowed: {cost0:.2} -> {cost1:.2} CPU ticks per simulated s"
    );
}

/// `felis bench --load --light` with thresholds, as CI runs it (alone): a
/// walk at rate 1 under 5 pollers, a writer, 3 stream clients, a recording and the Rerun
/// stream keeps real time within 2 % and answers within 250 ms at the 99th percentile
/// (release build, idle machine: 0.01 % and a few ms). An impossible bound fails it.
#[test]
fn the_server_under_a_light_load_holds_its_pacing_and_latency() {
    let _alone = alone();
    let bench = |secs: &str, p99: &str| {
        Command::new(env!("CARGO_BIN_EXE_felis"))
            .args(["bench", "--load", "--light", "--duration", secs])
            .args(["--max-p99-ms", p99, "--max-pacing-percent", "2"])
            .output()
            .unwrap()
    };
    let out = bench("10", "250");
    let said = String::from_utf8_lossy(&out.stderr);
    let figures: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {said}"));
    assert!(out.status.success(), "{said}\n{figures}");
    assert!(
        figures["state_latency_ms"]["n"].as_u64().unwrap() > 200,
        "{figures}"
    );
    let out = bench("3", "0.001");
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "an impossible p99 bound passed");
    assert!(said.contains("--max-p99-ms 0.001"), "{said}");
}
