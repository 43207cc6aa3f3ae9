//! Job arrays on a Slurm cluster: the executor behind `felis tune --executor slurm` and
//! `felis sweep --executor slurm`. Each task is one `felis` command line whose stdout is
//! its result (a candidate's evaluation, a run's report); the driver submits them as one
//! job array (`--slurm-batch` tasks in turn per array element), waits, reads the results
//! back in task order and resubmits the tasks that left none (killed, timed out, failed,
//! unreadable) a bounded number of times. A work folder left by the same work keeps its
//! results, so an interrupted command resumes; SIGINT or SIGTERM cancels the array. The
//! work folder must be on a file system every node shares, and the binary at the same path
//! on every node (docs/tuning.md, "A larger search over many machines: Slurm").

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicI32, Ordering};
use std::time::{Duration, Instant};

/// Slurm's default `MaxArraySize` is 1001: array indices stay below 1000.
const MAX_ELEMENTS: usize = 1000;
/// How often a wait looks for a signal: a cancel is prompt at any --slurm-poll.
const SLICE: Duration = Duration::from_millis(100);
/// The work a folder holds (see [`Slurm::folder`]).
const MANIFEST: &str = "manifest.txt";
/// The id of the last job array submitted into a work folder.
const JOB: &str = "job.txt";

#[derive(Clone, Copy, Default, PartialEq, ValueEnum)]
pub enum Executor {
    /// This machine's cores.
    #[default]
    Local,
    /// Job arrays on a Slurm cluster (`sbatch`, `squeue`, `scancel` on the PATH).
    Slurm,
}

/// Where the work runs, and the Slurm options when on a cluster.
#[derive(Args, Clone)]
pub struct ExecutorArgs {
    /// Where the runs go: this machine's cores, or Slurm job arrays (one task per
    /// candidate or run).
    #[arg(long, value_enum, default_value = "local")]
    pub executor: Executor,
    /// Slurm partition (sbatch --partition); default: the cluster's.
    #[arg(long, value_name = "NAME")]
    pub slurm_partition: Option<String>,
    /// Time limit of each array element, its --slurm-batch tasks together (sbatch --time,
    /// e.g. 10 or 0:10:00). An element over it is killed by Slurm and its unfinished
    /// tasks are retried like failed ones.
    #[arg(long, value_name = "TIME")]
    pub slurm_time: Option<String>,
    /// At most this many array elements run at once (sbatch --array=...%N).
    #[arg(long, value_name = "N")]
    pub slurm_array_size: Option<usize>,
    /// Tasks (candidates or runs) per array element, run one after another, so that an
    /// element lasts long enough to be worth its wait in the queue.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub slurm_batch: usize,
    /// An extra sbatch argument (repeatable), e.g. --slurm-arg=--account=cats.
    #[arg(long, value_name = "ARG", allow_hyphen_values = true)]
    pub slurm_arg: Vec<String>,
    /// Resubmissions of a task that left no result before the command fails.
    #[arg(long, value_name = "N", default_value_t = 2)]
    pub slurm_retries: usize,
    /// Work folder on a file system every node shares (task scripts, results, logs);
    /// default: beside the output (tune) or ./felis-slurm (sweep). Results of the same
    /// work left there are kept (an interrupted command resumes); other work is cleared.
    #[arg(long, value_name = "DIR")]
    pub slurm_dir: Option<PathBuf>,
    /// The felis binary the tasks run (the same path on every node); default: this one.
    #[arg(long, value_name = "PATH")]
    pub slurm_felis: Option<PathBuf>,
    /// Seconds between two looks at the queue (squeue) while an array runs.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0)]
    pub slurm_poll: f64,
    /// Longest wait for one job array, queueing included (minutes); then its tasks are
    /// cancelled and count as failed, so a stuck queue never hangs the driver.
    #[arg(long, value_name = "MIN", default_value_t = 120.0)]
    pub slurm_max_wait: f64,
}

/// A cluster to run job arrays on.
pub struct Slurm {
    args: ExecutorArgs,
    felis: PathBuf,
    cwd: PathBuf,
    dir: PathBuf,
}

/// One task's outcome after every attempt.
struct Failure {
    task: usize,
    /// Its array element in the last attempt.
    element: usize,
    why: String,
}

/// The first SIGINT or SIGTERM received (0: none): the wait cancels its array on it.
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    // A second signal ends the driver at once, as the default action would have.
    if SIGNAL.swap(sig, Ordering::SeqCst) != 0 {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(128 + sig) };
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

impl Slurm {
    /// The cluster of `args`, if its executor is Slurm; `default_dir` holds the work
    /// folder unless --slurm-dir names one.
    pub fn of(args: &ExecutorArgs, default_dir: &Path) -> Result<Option<Self>> {
        if args.executor == Executor::Local {
            return Ok(None);
        }
        if args.slurm_array_size == Some(0) {
            bail!("--slurm-array-size must be >= 1");
        }
        if args.slurm_batch == 0 {
            bail!("--slurm-batch must be >= 1");
        }
        if !(args.slurm_max_wait.is_finite() && args.slurm_max_wait > 0.0) {
            bail!("--slurm-max-wait must be > 0 minutes");
        }
        if !(args.slurm_poll.is_finite() && args.slurm_poll > 0.0) {
            bail!("--slurm-poll must be > 0 seconds");
        }
        let felis = match &args.slurm_felis {
            Some(p) => p.clone(),
            None => std::env::current_exe().context("locating this felis binary")?,
        };
        let cwd = std::env::current_dir()?;
        let dir = cwd.join(args.slurm_dir.as_deref().unwrap_or(default_dir));
        // Fail now, not after the first generation, if there is no Slurm.
        let sinfo = Command::new("sinfo").args(["-h", "-o", "%P"]).output();
        match sinfo {
            Ok(o) if o.status.success() => {}
            Ok(o) => bail!(
                "--executor slurm: sinfo failed: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            ),
            Err(e) => bail!("--executor slurm: cannot run sinfo ({e}); is Slurm installed?"),
        }
        // Ctrl-C or a SIGTERM (a login node's session ending) must not leave an array
        // running without its driver.
        for sig in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: the handler only swaps an atomic (and may _exit).
            unsafe {
                libc::signal(
                    sig,
                    on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t,
                )
            };
        }
        Ok(Some(Slurm {
            args: args.clone(),
            felis,
            cwd,
            dir,
        }))
    }

    /// The work folder of one job array (`name` under the work folder) for the work that
    /// `work` describes: whatever decides the tasks' results besides the felis binary
    /// (their command lines and inputs). A folder left by the same work and binary is
    /// kept with its results, so [`Slurm::run`] submits only the tasks that have none;
    /// any other is emptied.
    pub fn folder(&self, name: &str, work: &str) -> Result<PathBuf> {
        let d = self.dir.join(name);
        // A driver killed without cancelling (SIGKILL, a lost login node) leaves its array
        // running: a second one into the same folder would race it for the same files.
        if let Ok(job) = std::fs::read_to_string(d.join(JOB)) {
            let job = job.trim();
            if let Ok(Some(state)) = listed(job) {
                bail!(
                    "slurm: job {job}, submitted into {} by an earlier felis, is still {state}: that driver ended without cancelling it; wait for it to end or `scancel {job}`, then run this again",
                    d.display()
                );
            }
        }
        let manifest = format!("{}\n{work}\n", self.binary());
        let m = d.join(MANIFEST);
        if std::fs::read_to_string(&m).is_ok_and(|old| old == manifest) {
            return Ok(d);
        }
        if d.exists() {
            eprintln!(
                "slurm: {} holds other work (no {MANIFEST}, or another); clearing it",
                d.display()
            );
            std::fs::remove_dir_all(&d).with_context(|| format!("clearing {}", d.display()))?;
        }
        std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
        std::fs::write(&m, manifest).with_context(|| format!("writing {}", m.display()))?;
        Ok(d)
    }

    /// The binary the tasks run, by path, size and modification time: a rebuilt felis
    /// may compute other results, so its folder's results are not reused.
    fn binary(&self) -> String {
        let meta = std::fs::metadata(&self.felis).ok();
        let modified = meta
            .as_ref()
            .and_then(|m| m.modified().ok())
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map(|d| d.as_nanos());
        format!(
            "felis {} ({:?} bytes, modified {:?} ns after the epoch)",
            self.felis.display(),
            meta.map(|m| m.len()),
            modified
        )
    }

    /// Run one task per argument list (`felis ARGS...`) as a job array in `dir` (from
    /// [`Slurm::folder`]); `parse` turns a task's stdout into its result, and a task whose
    /// stdout does not parse has failed. Results come back in task order. Tasks with a
    /// result in `dir` already are not run again.
    pub fn run<T>(
        &self,
        dir: &Path,
        name: &str,
        tasks: &[Vec<String>],
        parse: impl Fn(&str) -> Result<T>,
    ) -> Result<Vec<T>> {
        let batch = self.args.slurm_batch;
        let elements = tasks.len().div_ceil(batch);
        if elements > MAX_ELEMENTS {
            bail!(
                "{} tasks, {batch} per array element (--slurm-batch): {elements} elements, but a \
                 job array holds at most {MAX_ELEMENTS} (raise --slurm-batch or split the work)",
                tasks.len()
            );
        }
        let read = |i: usize| {
            std::fs::read_to_string(result_path(dir, i))
                .map_err(anyhow::Error::from)
                .and_then(|text| parse(&text))
        };
        let mut results: Vec<Option<T>> = (0..tasks.len()).map(|i| read(i).ok()).collect();
        let mut pending: Vec<usize> = (0..tasks.len()).filter(|&i| results[i].is_none()).collect();
        if pending.len() < tasks.len() {
            eprintln!(
                "slurm: {name}: {} of {} tasks kept from an earlier run in {}; submitting the other {}",
                tasks.len() - pending.len(),
                tasks.len(),
                dir.display(),
                pending.len()
            );
        }
        let mut failures: Vec<Failure> = Vec::new();
        // A resumed run numbers its attempts after the earlier run's, so that their
        // scripts and logs stay for a look.
        let first = (0..)
            .find(|n| !dir.join(format!("attempt-{n}.sh")).exists())
            .expect("a free attempt number");
        let mut attempt = first;
        for retry in 0..=self.args.slurm_retries {
            if pending.is_empty() {
                break;
            }
            attempt = first + retry;
            if retry > 0 {
                eprintln!(
                    "slurm: {name}: {} of {} tasks left no result ({}); resubmitting (retry {retry} of {})",
                    pending.len(),
                    tasks.len(),
                    failures
                        .iter()
                        .map(|f| format!("task {}: {}", f.task, f.why))
                        .collect::<Vec<_>>()
                        .join("; "),
                    self.args.slurm_retries
                );
            }
            self.check_signal(name, None, dir)?;
            let script = dir.join(format!("attempt-{attempt}.sh"));
            std::fs::write(&script, self.script(dir, tasks, &pending, attempt))
                .with_context(|| format!("writing {}", script.display()))?;
            let job = self.submit(&script, dir, name, pending.len().div_ceil(batch), attempt)?;
            std::fs::write(dir.join(JOB), format!("{job}\n"))
                .with_context(|| format!("writing {}", dir.join(JOB).display()))?;
            self.wait(&job, name, dir)?;
            failures.clear();
            for (k, &i) in pending.iter().enumerate() {
                match read(i) {
                    Ok(r) => results[i] = Some(r),
                    Err(e) => failures.push(Failure {
                        task: i,
                        element: k / batch,
                        why: format!(
                            "{} (log {})",
                            first_line(&e.to_string()),
                            log_path(dir, i, attempt).display()
                        ),
                    }),
                }
            }
            pending = failures.iter().map(|f| f.task).collect();
        }
        if !failures.is_empty() {
            bail!(
                "slurm: {name}: {} of {} tasks failed after {} attempts:\n{}",
                failures.len(),
                tasks.len(),
                self.args.slurm_retries + 1,
                self.failure_lines(dir, tasks, &failures, attempt)
            );
        }
        Ok(results.into_iter().flatten().collect())
    }

    /// Each failed task: its command line, why, and the end of its last attempt's log and
    /// of its array element's (where Slurm writes, e.g., that the time limit was hit).
    fn failure_lines(
        &self,
        dir: &Path,
        tasks: &[Vec<String>],
        failures: &[Failure],
        attempt: usize,
    ) -> String {
        let lines: Vec<String> = failures
            .iter()
            .map(|f| {
                let log = |p: PathBuf| std::fs::read_to_string(p).unwrap_or_default();
                let text = log(log_path(dir, f.task, attempt))
                    + &log(element_log_path(dir, f.element, attempt));
                let tail: Vec<&str> = text.lines().rev().take(3).collect();
                format!(
                    "  task {} (felis {}): {}{}",
                    f.task,
                    tasks[f.task].join(" "),
                    f.why,
                    tail.iter()
                        .rev()
                        .map(|l| format!("\n    | {l}"))
                        .collect::<String>()
                )
            })
            .collect();
        lines.join("\n")
    }

    /// The job script of one attempt: array element e runs the e-th batch of `pending`
    /// tasks in turn, each task's stdout its result and its stderr its log (Slurm's own
    /// messages, such as a time limit's, go to the element's log). Each task uses the
    /// CPUs Slurm gave it (the node's cores are shared with other tasks).
    fn script(
        &self,
        dir: &Path,
        tasks: &[Vec<String>],
        pending: &[usize],
        attempt: usize,
    ) -> String {
        let mut s = format!(
            "#!/bin/sh\n# Written by felis (server/src/tuning/slurm.rs), attempt {attempt}: array element e \
             runs the tasks of line e in turn.\n\
             export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\n\
             case \"$SLURM_ARRAY_TASK_ID\" in\n",
        );
        let felis = quote(&self.felis.to_string_lossy());
        for (e, batch) in pending.chunks(self.args.slurm_batch).enumerate() {
            let runs: Vec<String> = batch
                .iter()
                .map(|&i| {
                    let args: Vec<String> = tasks[i].iter().map(|a| quote(a)).collect();
                    format!(
                        "{felis} {} >{} 2>{}",
                        args.join(" "),
                        quote(&result_path(dir, i).to_string_lossy()),
                        quote(&log_path(dir, i, attempt).to_string_lossy())
                    )
                })
                .collect();
            s.push_str(&format!("{e}) {} ;;\n", runs.join("; ")));
        }
        s.push_str("*) echo \"felis: no element $SLURM_ARRAY_TASK_ID\" >&2; exit 2 ;;\nesac\n");
        s
    }

    fn submit(
        &self,
        script: &Path,
        dir: &Path,
        name: &str,
        elements: usize,
        attempt: usize,
    ) -> Result<String> {
        let mut array = format!("0-{}", elements - 1);
        if let Some(n) = self.args.slurm_array_size {
            array.push_str(&format!("%{n}"));
        }
        let mut cmd = Command::new("sbatch");
        cmd.arg("--parsable")
            .arg(format!("--job-name=felis-{name}"))
            .arg(format!("--array={array}"))
            .arg(format!("--chdir={}", self.cwd.display()))
            // The element's index in Slurm's file-name pattern.
            .arg(format!(
                "--output={}",
                element_log_path(dir, "%a", attempt).display()
            ));
        if let Some(p) = &self.args.slurm_partition {
            cmd.arg(format!("--partition={p}"));
        }
        if let Some(t) = &self.args.slurm_time {
            cmd.arg(format!("--time={t}"));
        }
        cmd.args(&self.args.slurm_arg).arg(script);
        let out = cmd.output().context("running sbatch")?;
        if !out.status.success() {
            bail!(
                "sbatch refused the job: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        // `--parsable` prints "jobid" or "jobid;cluster".
        let text = String::from_utf8_lossy(&out.stdout);
        let id = text.trim().split(';').next().unwrap_or("").to_string();
        if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
            bail!("sbatch printed no job id: {text:?}");
        }
        eprintln!("slurm: {name}: submitted job {id} ({elements} array elements)");
        Ok(id)
    }

    /// After SIGINT or SIGTERM: cancels `job` (if any) and fails with a message saying
    /// how to resume.
    fn check_signal(&self, name: &str, job: Option<&str>, dir: &Path) -> Result<()> {
        let sig = SIGNAL.load(Ordering::SeqCst);
        if sig == 0 {
            return Ok(());
        }
        let cancelled = match job {
            Some(job) => {
                let st = Command::new("scancel").arg(job).status();
                if st.is_ok_and(|s| s.success()) {
                    format!("job {job} cancelled")
                } else {
                    format!("scancel {job} failed: cancel it yourself")
                }
            }
            None => "nothing submitted".into(),
        };
        bail!(
            "slurm: {name}: stopped by {} ({cancelled}); the same command resumes, keeping \
             the finished tasks' results in {}",
            signal_name(sig),
            dir.display()
        )
    }

    /// Until no task of the job is queued or running, or --slurm-max-wait has passed (then
    /// the job is cancelled: its unfinished tasks leave no result); fails after SIGINT or
    /// SIGTERM, the job cancelled.
    fn wait(&self, job: &str, name: &str, dir: &Path) -> Result<()> {
        let deadline = Instant::now() + Duration::from_secs_f64(self.args.slurm_max_wait * 60.0);
        let poll = Duration::from_secs_f64(self.args.slurm_poll);
        let mut cancelled = false;
        loop {
            self.check_signal(name, Some(job), dir)?;
            if let Ok(None) = listed(job) {
                return Ok(());
            }
            if !cancelled && Instant::now() > deadline {
                eprintln!(
                    "slurm: {name}: job {job} still queued or running after {} min; cancelling it",
                    self.args.slurm_max_wait
                );
                let _ = Command::new("scancel").arg(job).status();
                cancelled = true;
            }
            // After a cancel, give Slurm a minute to end the tasks before giving up on them.
            if cancelled && Instant::now() > deadline + Duration::from_secs(60) {
                return Ok(());
            }
            let next = Instant::now() + poll;
            while Instant::now() < next {
                self.check_signal(name, Some(job), dir)?;
                std::thread::sleep(SLICE.min(next.saturating_duration_since(Instant::now())));
            }
        }
    }
}

/// What the queue says of a job: None once it is over (no longer listed, or purged), its
/// elements' states while listed (e.g. "RUNNING PENDING"), Err when squeue cannot tell.
fn listed(job: &str) -> Result<Option<String>, ()> {
    let o = Command::new("squeue")
        .args(["-h", "-j", job, "-o", "%T"])
        .output()
        .map_err(|_| ())?;
    let text = String::from_utf8_lossy(&o.stdout);
    if o.status.success() {
        let mut states: Vec<&str> = text.split_whitespace().collect();
        states.sort_unstable();
        states.dedup();
        Ok((!states.is_empty()).then(|| states.join(" ").to_lowercase()))
    } else if String::from_utf8_lossy(&o.stderr).contains("Invalid job id") {
        Ok(None)
    } else {
        Err(())
    }
}

fn result_path(dir: &Path, task: usize) -> PathBuf {
    dir.join(format!("task-{task}.out"))
}

fn log_path(dir: &Path, task: usize, attempt: usize) -> PathBuf {
    dir.join(format!("task-{task}.attempt-{attempt}.log"))
}

/// What Slurm and the shell of an array element wrote (its tasks write their own logs).
fn element_log_path(dir: &Path, element: impl std::fmt::Display, attempt: usize) -> PathBuf {
    dir.join(format!("element-{element}.attempt-{attempt}.log"))
}

fn first_line(s: &str) -> &str {
    s.lines().next().unwrap_or("")
}

/// One shell word, single-quoted.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        executor: ExecutorArgs,
    }

    /// The executor options of `felis ... ARGS`.
    fn options(args: &[&str]) -> ExecutorArgs {
        Cli::parse_from(std::iter::once("felis").chain(args.iter().copied())).executor
    }

    fn slurm(args: &[&str], felis: &str, dir: &Path) -> Slurm {
        Slurm {
            args: options(args),
            felis: felis.into(),
            cwd: "/".into(),
            dir: dir.into(),
        }
    }

    #[test]
    fn each_array_element_runs_its_batch_of_tasks_in_turn_with_any_argument_quoted() {
        let s = slurm(
            &["--slurm-batch", "2"],
            "/opt/felis bin/felis",
            "/tmp".as_ref(),
        );
        let tasks: Vec<Vec<String>> = (0..4)
            .map(|i| vec!["run".into(), "--set".into(), format!("a.b='{i}'")])
            .collect();
        // Attempt 1 of tasks 0, 2 and 3: two elements.
        let script = s.script("/w".as_ref(), &tasks, &[0, 2, 3], 1);
        let run = |i: usize| {
            format!(
                "'/opt/felis bin/felis' 'run' '--set' 'a.b='\\''{i}'\\''' \
                 >'/w/task-{i}.out' 2>'/w/task-{i}.attempt-1.log'"
            )
        };
        assert!(
            script.contains(&format!(
                "\n0) {}; {} ;;\n1) {} ;;\n*)",
                run(0),
                run(2),
                run(3)
            )),
            "{script}"
        );
        assert!(script.contains("*) echo \"felis: no element"));
        // The quoted word reads back as the argument.
        let out = Command::new("sh")
            .args(["-c", &format!("printf %s {}", quote("a'b \"c\" $d"))])
            .output()
            .unwrap();
        assert_eq!(String::from_utf8_lossy(&out.stdout), "a'b \"c\" $d");
    }

    #[test]
    fn a_folder_keeps_the_results_of_the_same_work_and_clears_any_other() {
        let root = std::env::temp_dir().join(format!("felis-slurm-folder-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let felis = root.join("felis");
        std::fs::write(&felis, "v1").unwrap();
        let s = slurm(&[], felis.to_str().unwrap(), &root);
        let result = |d: &Path| d.join("task-0.out");
        let d = s.folder("sweep", "run --psi 0.1").unwrap();
        std::fs::write(result(&d), "done").unwrap();
        // The same work: kept.
        s.folder("sweep", "run --psi 0.1").unwrap();
        assert!(result(&d).exists());
        // Other work: cleared.
        s.folder("sweep", "run --psi 0.2").unwrap();
        assert!(!result(&d).exists());
        std::fs::write(result(&d), "done").unwrap();
        // The same work by a rebuilt binary: cleared.
        std::thread::sleep(Duration::from_millis(20));
        std::fs::write(&felis, "v22").unwrap();
        s.folder("sweep", "run --psi 0.2").unwrap();
        assert!(!result(&d).exists());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn the_options_are_checked_naming_the_flag() {
        let refused = |args: &[&str]| {
            let e = Slurm::of(&options(args), "x".as_ref())
                .err()
                .expect("refused");
            e.to_string()
        };
        assert!(refused(&["--executor", "slurm", "--slurm-poll", "0"]).contains("--slurm-poll"));
        assert!(refused(&["--executor", "slurm", "--slurm-poll", "inf"]).contains("--slurm-poll"));
        assert!(refused(&["--executor", "slurm", "--slurm-batch", "0"]).contains("--slurm-batch"));
        let o = options(&[]);
        assert_eq!((o.slurm_poll, o.slurm_batch), (30.0, 1));
    }
}
