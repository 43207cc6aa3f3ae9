//! Tuning and sweeps through a real Slurm: the one-node cluster of
//! `tests/slurm/cluster.sh` (which `.ci/run` starts). A search and a sweep on the cluster
//! must equal the same work on this machine's cores, in batches too; a killed task is
//! retried; a task that always fails is reported without hanging the driver or harming
//! the checkpoint; a SIGTERM cancels the array and the same command resumes, keeping the
//! finished runs; a SIGKILLed driver's array is named, not raced.
use serde_json::Value;
mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The cluster's configuration: `SLURM_CONF`, or the one `tests/slurm/cluster.sh` writes.
fn slurm_conf() -> String {
    let conf = std::env::var("SLURM_CONF").unwrap_or_else(|_| {
        let dir = std::env::var("FELIS_SLURM_DIR").unwrap_or_else(|_| "/tmp/felis-slurm".into());
        format!("{dir}/slurm.conf")
    });
    // The tests run side by side, so the node may be busy with another test's tasks: any
    // state that takes jobs will do (sinfo's short states, with flags such as `*` cut).
    let ok = Command::new("sinfo")
        .args(["-h", "-o", "%t"])
        .env("SLURM_CONF", &conf)
        .output()
        .is_ok_and(|o| {
            o.status.success()
                && String::from_utf8_lossy(&o.stdout).lines().any(|state| {
                    let state = state.trim_end_matches(|c: char| !c.is_ascii_alphabetic());
                    ["idle", "mix", "alloc", "comp"].contains(&state)
                })
        });
    assert!(
        ok,
        "no Slurm node up with SLURM_CONF={conf}: start the one-node cluster with \
         `bash tests/slurm/cluster.sh start` (as root, after `apt-get install slurm-wlm munge`; \
         .ci/run does both)"
    );
    conf
}

/// The queue is looked at every 0.5 s (the default 30 s would make each test minutes).
const POLL: [&str; 2] = ["--slurm-poll", "0.5"];

/// `felis ARGS` with the cluster's configuration, its stdout and stderr piped.
fn spawn_felis(args: &[String]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_felis"))
        .args(args)
        .env("SLURM_CONF", slurm_conf())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run felis")
}

/// `felis ARGS` with the cluster's configuration, killed if it runs over `limit`.
fn felis_within(args: &[String], limit: Duration) -> Output {
    let mut child = spawn_felis(args);
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("felis {} ran over {limit:?}", args.join(" "));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.wait_with_output().unwrap()
}

fn ok(out: Output) -> Output {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn args(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

fn path(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

fn tune_args(space: &Path, out: &Path, budget: &str, extra: &[&str]) -> Vec<String> {
    let mut a = args(&["tune", "--space", &path(space), "--budget", budget]);
    a.extend(args(&["--seed", "3", "--out", &path(out), "--quiet"]));
    a.extend(args(extra));
    if extra.contains(&"slurm") {
        a.extend(args(&POLL));
    }
    a
}

/// What a search leaves: the set, the checkpoint, and the report without its wall time
/// and provenance (the command lines differ).
fn search_result(out: &Path) -> (String, String, Value) {
    let read = |p: PathBuf| std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{p:?}: {e}"));
    let mut report: Value = serde_json::from_str(&read(out.with_extension("report.json"))).unwrap();
    let o = report.as_object_mut().unwrap();
    o.remove("wall_s");
    let provenance = o
        .remove("provenance")
        .expect("a search report says what made it");
    assert_eq!(provenance["felis"], env!("CARGO_PKG_VERSION"));
    (
        read(out.to_path_buf()),
        read(out.with_extension("checkpoint.json")),
        report,
    )
}

#[test]
fn a_search_on_slurm_equals_the_local_search_bit_for_bit() {
    let dir = temp_dir("slurm-tune");
    let space = tiny_space(&dir);
    let (local, cluster) = (dir.join("local/t.json"), dir.join("cluster/t.json"));
    let minutes = Duration::from_secs(600);
    ok(felis_within(&tune_args(&space, &local, "12", &[]), minutes));
    let out = ok(felis_within(
        &tune_args(
            &space,
            &cluster,
            "12",
            &["--executor", "slurm", "--slurm-array-size", "2"],
        ),
        minutes,
    ));
    // Two generations of six candidates, each a job array on the cluster.
    for g in ["gen-0001", "gen-0002"] {
        let d = dir.join("cluster/t.slurm").join(g);
        assert!(d.join("attempt-0.sh").is_file(), "{d:?}");
        for i in 0..6 {
            assert!(d.join(format!("candidate-{i}.json")).is_file());
            assert!(d.join(format!("task-{i}.out")).is_file());
        }
    }
    let (a, b) = (search_result(&local), search_result(&cluster));
    assert_eq!(a.0, b.0, "the tuned sets differ");
    assert_eq!(a.1, b.1, "the checkpoints differ");
    assert_eq!(a.2, b.2, "the reports differ");
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(!log.contains("resubmitting"), "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run's JSON without what depends on where and how fast it ran.
fn figures_of(mut run: Value) -> Value {
    let o = run.as_object_mut().unwrap();
    o.remove("wall_s");
    o.remove("realtime_factor");
    o["provenance"]
        .as_object_mut()
        .unwrap()
        .remove("command_line");
    run
}

fn sweep_args(psi: &str, duration: &str, extra: &[&str]) -> Vec<String> {
    let mut a = args(&[
        "sweep",
        "--psi",
        psi,
        "--duration",
        duration,
        "--warmup",
        "1",
    ]);
    a.extend(args(&["--set", "sim.fall.stall_s=1.4", "--json"]));
    a.extend(args(extra));
    if extra.contains(&"slurm") {
        a.extend(args(&POLL));
    }
    a
}

fn runs(out: &Output) -> Vec<Value> {
    let v: Value = serde_json::from_slice(&out.stdout).expect("a JSON array of runs");
    v.as_array()
        .unwrap()
        .iter()
        .cloned()
        .map(figures_of)
        .collect()
}

#[test]
fn a_sweep_on_slurm_equals_the_local_sweep() {
    let dir = temp_dir("slurm-sweep");
    let limit = Duration::from_secs(600);
    let local = ok(felis_within(&sweep_args("0.1:0.25:0.05", "3", &[]), limit));
    let on_slurm = ok(felis_within(
        &sweep_args(
            "0.1:0.25:0.05",
            "3",
            &["--executor", "slurm", "--slurm-dir", &path(&dir)],
        ),
        limit,
    ));
    let (a, b) = (runs(&local), runs(&on_slurm));
    assert_eq!(a.len(), 4);
    assert_eq!(a, b);
    // Each run says which task made it.
    let v: Value = serde_json::from_slice(&on_slurm.stdout).unwrap();
    let cl = v[2]["provenance"]["command_line"].as_array().unwrap();
    assert_eq!(cl[1], "run");
    assert!(cl.iter().any(|a| a == "0.2"), "{cl:?}");
    // Three runs per array element: the same runs from two elements.
    let batched = ok(felis_within(
        &sweep_args(
            "0.1:0.25:0.05",
            "3",
            &[
                "--executor",
                "slurm",
                "--slurm-dir",
                &path(&dir.join("b")),
                "--slurm-batch",
                "3",
            ],
        ),
        limit,
    ));
    assert_eq!(runs(&batched), a);
    let log = String::from_utf8_lossy(&batched.stderr);
    assert!(log.contains("(2 array elements)"), "{log}");
    for i in 0..4 {
        assert!(dir
            .join(format!("b/sweep/task-{i}.attempt-0.log"))
            .is_file());
    }
    // A sweep on the cluster prints JSON: the table is refused up front.
    let out = felis_within(
        &args(&["sweep", "--psi", "0.1:0.1:0.1", "--executor", "slurm"]),
        limit,
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("give --json or --lines"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The pids of running `felis run` processes whose arguments include `marker`.
fn tasks_with(marker: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if args.get(1).is_some_and(|a| a == "run") && args.iter().any(|a| a == marker) {
            pids.push(pid);
        }
    }
    pids
}

#[test]
fn a_task_killed_mid_run_is_retried_and_the_sweep_still_equals_the_local_one() {
    let dir = temp_dir("slurm-kill");
    // A marker value only this test's runs carry, to find its task among the others.
    let marker = "sim.fall.stall_s=1.47";
    let sweep = |extra: &[&str]| {
        let mut a = args(&["sweep", "--psi", "0.15:0.2:0.05", "--duration", "12"]);
        a.extend(args(&["--set", marker, "--json"]));
        a.extend(args(extra));
        a
    };
    let driver = {
        let a = sweep(&[
            "--executor",
            "slurm",
            "--slurm-dir",
            &path(&dir),
            POLL[0],
            POLL[1],
        ]);
        std::thread::spawn(move || felis_within(&a, Duration::from_secs(600)))
    };
    // Kill the first task seen running, once.
    let t0 = Instant::now();
    let killed = loop {
        if let Some(pid) = tasks_with(marker).first() {
            std::thread::sleep(Duration::from_millis(300));
            let st = Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status();
            break st.unwrap().success();
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "no task started");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(killed, "the task ended before it could be killed");
    let out = ok(driver.join().unwrap());
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(
        log.contains("of 2 tasks left no result") && log.contains("resubmitting (retry 1 of 2)"),
        "{log}"
    );
    let local = ok(felis_within(&sweep(&[]), Duration::from_secs(600)));
    assert_eq!(runs(&local), runs(&out));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_task_that_always_fails_is_reported_and_leaves_the_checkpoint_resumable() {
    let dir = temp_dir("slurm-fail");
    let space = tiny_space(&dir);
    let out = dir.join("t.json");
    // Every task runs a "felis" that fails at once: the first generation cannot finish.
    let broken = felis_within(
        &tune_args(
            &space,
            &out,
            "12",
            &[
                "--executor",
                "slurm",
                "--slurm-felis",
                "/bin/false",
                "--slurm-retries",
                "1",
            ],
        ),
        Duration::from_secs(300),
    );
    assert!(!broken.status.success());
    let log = String::from_utf8_lossy(&broken.stderr);
    assert!(
        log.contains("tune-gen-1: 6 of 6 tasks failed after 2 attempts"),
        "{log}"
    );
    assert!(log.contains("task-0.attempt-1.log"), "{log}");
    // The checkpoint still holds the start (generation 0) and the search resumes from it
    // to the same result as an uninterrupted local search.
    let ck: Value = serde_json::from_str(
        &std::fs::read_to_string(out.with_extension("checkpoint.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(ck["es"]["generation"], 0);
    ok(felis_within(
        &tune_args(&space, &out, "12", &["--resume", "--executor", "slurm"]),
        Duration::from_secs(600),
    ));
    let local = dir.join("local/t.json");
    ok(felis_within(
        &tune_args(&space, &local, "12", &[]),
        Duration::from_secs(600),
    ));
    let (a, b) = (search_result(&local), search_result(&out));
    assert_eq!((a.0, a.1), (b.0, b.1));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The task results of a sweep's work folder that hold a run report, by task.
fn finished_runs(folder: &Path) -> Vec<(usize, String)> {
    (0..4)
        .filter_map(|i| {
            let text = std::fs::read_to_string(folder.join(format!("task-{i}.out"))).ok()?;
            let v: Value = serde_json::from_str(&text).ok()?;
            v["steps_simulated"].is_u64().then_some((i, text))
        })
        .collect()
}

/// The 4-run sweep on the cluster, its work folder in `dir`, one array element at a time so
/// that the first run ends long before the last.
fn one_at_a_time_sweep(dir: &Path) -> Vec<String> {
    sweep_args(
        "0.1:0.25:0.05",
        "3",
        &[
            "--executor",
            "slurm",
            "--slurm-dir",
            &path(dir),
            "--slurm-array-size",
            "1",
        ],
    )
}

/// Wait for `ready` to give a value while `driver` still runs, at most `limit`.
fn while_running<T>(
    driver: &mut std::process::Child,
    limit: Duration,
    what: &str,
    mut ready: impl FnMut() -> Option<T>,
) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(v) = ready() {
            return v;
        }
        assert!(t0.elapsed() < limit, "{what}: not within {limit:?}");
        assert!(
            driver.try_wait().unwrap().is_none(),
            "{what}: felis ended first"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// SIGTERM the driver: it must end within 5 s, and fail.
fn sigterm(mut driver: std::process::Child) -> Output {
    let st = Command::new("kill")
        .args(["-TERM", &driver.id().to_string()])
        .status();
    assert!(st.unwrap().success());
    let t0 = Instant::now();
    while driver.try_wait().unwrap().is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "the driver ignored SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = driver.wait_with_output().unwrap();
    assert!(!out.status.success());
    out
}

/// Wait, at most `within`, for the queue to no longer list `job`.
fn until_unlisted(job: &str, within: Duration) {
    let t0 = Instant::now();
    loop {
        let q = Command::new("squeue")
            .args(["-h", "-j", job, "-o", "%T"])
            .env("SLURM_CONF", slurm_conf())
            .output()
            .unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            return;
        }
        assert!(t0.elapsed() < within, "job {job} still queued");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_sweep_stopped_by_sigterm_cancels_its_array_and_resumes_keeping_the_finished_runs() {
    let dir = temp_dir("slurm-resume");
    let folder = dir.join("sweep");
    let limit = Duration::from_secs(600);
    let a = one_at_a_time_sweep(&dir);
    let mut driver = spawn_felis(&a);
    while_running(&mut driver, limit, "a run to finish", || {
        (!finished_runs(&folder).is_empty()).then_some(())
    });
    let out = sigterm(driver);
    let log = String::from_utf8_lossy(&out.stderr);
    let job = log
        .split("submitted job ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .unwrap_or_else(|| panic!("no job id in: {log}"))
        .to_string();
    assert!(
        log.contains(&format!(
            "stopped by SIGTERM (job {job} cancelled); the same command resumes"
        )),
        "{log}"
    );
    // The array is gone from the queue, its unstarted runs never run.
    until_unlisted(&job, Duration::from_secs(10));
    let kept = finished_runs(&folder);
    assert!(kept.len() < 4, "every run finished: nothing was cancelled");
    // The same command again: the finished runs are kept, not run again, and the sweep
    // equals the local one.
    let resumed = ok(felis_within(&a, limit));
    let log = String::from_utf8_lossy(&resumed.stderr);
    assert!(
        log.contains(&format!(
            "{} of 4 tasks kept from an earlier run",
            kept.len()
        )),
        "{log}"
    );
    // The stopped run's script stays; the resumed one is the next attempt and holds only
    // the runs that had not finished.
    let first = std::fs::read_to_string(folder.join("attempt-0.sh")).unwrap();
    assert!(
        (0..4).all(|i| first.contains(&format!("task-{i}.out"))),
        "{first}"
    );
    let script = std::fs::read_to_string(folder.join("attempt-1.sh")).unwrap();
    for (i, text) in &kept {
        assert!(!script.contains(&format!("task-{i}.out")), "{script}");
        let now = std::fs::read_to_string(folder.join(format!("task-{i}.out"))).unwrap();
        assert_eq!(&now, text);
    }
    let local = ok(felis_within(&sweep_args("0.1:0.25:0.05", "3", &[]), limit));
    assert_eq!(runs(&resumed), runs(&local));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A driver killed without a chance to cancel (SIGKILL) leaves its array running; the same
/// command is then refused, naming the job, until it ends, so that two drivers never race
/// for one folder's files. Once cancelled, the command runs the sweep again.
#[test]
fn a_sigkilled_drivers_array_is_named_and_not_raced() {
    let dir = temp_dir("slurm-sigkill");
    let folder = dir.join("sweep");
    let limit = Duration::from_secs(600);
    let a = one_at_a_time_sweep(&dir);
    let mut driver = spawn_felis(&a);
    let job = while_running(&mut driver, limit, "a job to be submitted", || {
        let job = std::fs::read_to_string(folder.join("job.txt")).ok()?;
        Some(job.trim().to_string())
    });
    driver.kill().unwrap();
    driver.wait().unwrap();
    let again = felis_within(&a, limit);
    let err = String::from_utf8_lossy(&again.stderr);
    assert_eq!(again.status.code(), Some(1), "not refused: {err}");
    assert!(
        err.contains(&format!("slurm: job {job}, submitted into"))
            && err.contains(&format!("`scancel {job}`")),
        "{err}"
    );
    let st = Command::new("scancel")
        .arg(&job)
        .env("SLURM_CONF", slurm_conf())
        .status();
    assert!(st.unwrap().success());
    until_unlisted(&job, Duration::from_secs(30));
    let resumed = ok(felis_within(&a, limit));
    assert_eq!(runs(&resumed).len(), 4);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A search stopped (SIGTERM) within a generation resumes from its checkpoint with the same
/// candidates, bit for bit, so the generation's finished candidates are kept, not run
/// again, and the search ends as an uninterrupted one does.
#[test]
fn a_search_stopped_mid_generation_resumes_keeping_its_finished_candidates() {
    let dir = temp_dir("slurm-tune-resume");
    let space = tiny_space(&dir);
    let (local, cluster) = (dir.join("local/t.json"), dir.join("cluster/t.json"));
    let limit = Duration::from_secs(600);
    ok(felis_within(&tune_args(&space, &local, "12", &[]), limit));
    let slurm = ["--executor", "slurm", "--slurm-array-size", "1"];
    let mut driver = spawn_felis(&tune_args(&space, &cluster, "12", &slurm));
    let gen2 = dir.join("cluster/t.slurm/gen-0002");
    // A task's stdout file exists from its start; a finished one holds its evaluation.
    let finished = || {
        (0..6)
            .filter(|i| {
                std::fs::read_to_string(gen2.join(format!("task-{i}.out")))
                    .is_ok_and(|t| serde_json::from_str::<Value>(&t).is_ok())
            })
            .count()
    };
    while_running(&mut driver, limit, "a candidate of generation 2", || {
        (finished() > 0).then_some(())
    });
    sigterm(driver);
    let kept = finished();
    assert!((1..6).contains(&kept), "{kept} of 6 finished");
    let resume: Vec<&str> = slurm.iter().copied().chain(["--resume"]).collect();
    let resumed = ok(felis_within(
        &tune_args(&space, &cluster, "12", &resume),
        limit,
    ));
    let log = String::from_utf8_lossy(&resumed.stderr);
    assert!(
        log.contains(&format!("{kept} of 6 tasks kept from an earlier run")),
        "{log}"
    );
    let (a, b) = (search_result(&local), search_result(&cluster));
    assert_eq!(a.0, b.0, "the tuned sets differ");
    assert_eq!(a.1, b.1, "the checkpoints differ");
    let _ = std::fs::remove_dir_all(&dir);
}
