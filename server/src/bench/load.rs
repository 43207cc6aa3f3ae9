//! `felis bench --load`: the server under concurrent clients (pollers, writers, stream
//! readers), a recording and the Rerun stream: pacing, latency, memory.

use super::loopback::{
    free_port, latency_json, loop_options, raw, request, rerun_stream, serve_on_loopback,
};
use crate::serve::live;
use anyhow::Result;
use felis_sim::ParamSet;
use std::io::{Read, Write};
use std::net::SocketAddr;
use std::os::unix::process::CommandExt;
use std::time::{Duration, Instant};

/// How many clients of each kind load the server.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    /// Clients each polling `/api/state` at 10 Hz.
    pub pollers: usize,
    /// Clients alternating a Psi change and a push at 10 Hz.
    pub writers: usize,
    /// Clients on `/api/stream`: `slow` of them read 1 kB a second, one never reads.
    pub streams: usize,
    pub slow: usize,
}

impl Shape {
    pub const FULL: Shape = Shape {
        pollers: 50,
        writers: 4,
        streams: 10,
        slow: 2,
    };
    /// `--light`: what CI runs beside its other tests.
    pub const LIGHT: Shape = Shape {
        pollers: 5,
        writers: 1,
        streams: 3,
        slow: 1,
    };
}

/// The bounds `felis bench --load` holds the server to, if given: p99 of state reads and
/// of commands (ms), and the pacing error at rate 1 (percent, either sign).
#[derive(Debug, Clone, Copy, Default)]
pub struct Thresholds {
    pub p99_ms: Option<f64>,
    pub pacing_percent: Option<f64>,
}

/// How long after the clients start the pacing window opens.
const PACING_SETTLE: Duration = Duration::from_secs(1);

/// The server under load for `secs` wall seconds at rate 1: the clients of `shape`; a
/// recording in progress and the live Rerun stream, with the Rerun CLI connected to it
/// when it is on the PATH. Prints the figures as JSON, then fails if one is beyond
/// `limits`.
pub fn load(
    params: &ParamSet,
    psi: f64,
    secs: f64,
    shape: Shape,
    limits: Thresholds,
) -> Result<()> {
    if secs.is_nan() || secs <= 2.0 * PACING_SETTLE.as_secs_f64() {
        anyhow::bail!("--duration must be over 2 s with --load: the first second is not measured");
    }
    let Shape {
        pollers: n_pollers,
        writers: n_writers,
        streams: n_streams,
        slow,
    } = shape;
    let dir = std::env::temp_dir().join(format!("felis-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let rerun = rerun_stream()?;
    let rerun_url = rerun.as_ref().map(|l| l.url.clone());
    let options = live::Options {
        record: Some(("load".into(), dir.join("load.rrd"))),
        min_free_bytes: 0,
        ..loop_options(params, psi, live::Rate::Factor(1.0), None)
    };
    let server = serve_on_loopback(options, &dir, rerun)?;
    let (l, addr) = (&server.live, server.addr);
    // A viewer-side client of the Rerun stream, as a user's viewer would be.
    let viewer = rerun_viewer(rerun_url.as_deref().unwrap_or_default())?;
    std::thread::sleep(Duration::from_millis(1500));
    let rss0 = rss_kb();
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    let pollers = pollers(addr, deadline, n_pollers);
    let writers = writers(addr, deadline, n_writers, psi);
    let streams = stream_readers(addr, deadline, n_streams, slow);
    // The pacing is measured from one second after the clients started: their threads and
    // first connections are a start-up transient that the loop catches up on afterwards
    // (either way: runs of a debug build on an idle machine gave -7.6 % to +3.3 % over the
    // whole window, the sign set by where the window's ends fell).
    std::thread::sleep(PACING_SETTLE);
    let (w0, t0) = (Instant::now(), l.snapshot.borrow().state.t);
    let mut rss_max = rss0;
    while Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(250));
        rss_max = rss_max.max(rss_kb());
    }
    let (wall, sim) = (w0.elapsed().as_secs_f64(), l.snapshot.borrow().state.t - t0);
    let fallen = l.snapshot.borrow().state.fallen;
    let joined = |hs: Vec<std::thread::JoinHandle<Result<Vec<f64>>>>| -> Result<Vec<f64>> {
        let mut all = Vec::new();
        for h in hs {
            all.extend(h.join().expect("client")?);
        }
        Ok(all)
    };
    let reads = joined(pollers)?;
    let writes = joined(writers)?;
    let stream_bytes: Vec<usize> = streams
        .into_iter()
        .map(|s| s.join().expect("stream client").unwrap_or(0))
        .collect();
    let recording_bytes = std::fs::metadata(dir.join("load.rrd")).map_or(0, |m| m.len());
    server.stop();
    let viewer_connected = viewer.is_some();
    if let Some(v) = viewer {
        // Its whole group: the pip `rerun` is a wrapper around the viewer binary.
        let _ = std::process::Command::new("kill")
            .args(["--", &format!("-{}", v.id())])
            .status();
    }
    let _ = std::fs::remove_dir_all(&dir);
    let fast: Vec<usize> = stream_bytes[slow + 1..].to_vec();
    let error_percent = 100.0 * (sim / wall - 1.0);
    let (state_latency, command_latency) = (latency_json(reads, wall), latency_json(writes, wall));
    let p99 = |l: &serde_json::Value| l["p99"].as_f64().expect("a p99");
    let (read_p99, write_p99) = (p99(&state_latency), p99(&command_latency));
    println!(
        "{}",
        serde_json::json!({
            "bench": format!("rate 1; {n_pollers} clients polling GET /api/state at 10 Hz each and {n_writers} clients alternating PUT /api/psi and POST /api/perturb at 10 Hz each (a new connection per request), {n_streams} SSE clients on /api/stream ({slow} reading 1 kB/s, 1 never reading), a recording in progress and the live Rerun stream"),
            "rerun_viewer_connected": viewer_connected,
            "fallen": fallen,
            "rate1": {"wall_s": wall, "sim_s": sim, "error_percent": error_percent},
            "state_latency_ms": state_latency,
            "command_latency_ms": command_latency,
            "stream_kb_per_s": {"fast_min": *fast.iter().min().unwrap_or(&0) as f64 / 1024.0 / wall, "slow": stream_bytes[1..=slow].iter().map(|b| *b as f64 / 1024.0 / wall).collect::<Vec<_>>()},
            "recording_mb": recording_bytes as f64 / 1e6,
            "rss_kb": {"before": rss0, "max_during": rss_max, "after": rss_kb()},
        })
    );
    let mut beyond = Vec::new();
    if let Some(max) = limits.p99_ms {
        for (what, p99) in [("state reads", read_p99), ("commands", write_p99)] {
            if p99 > max {
                beyond.push(format!("p99 of {what} {p99:.1} ms > --max-p99-ms {max}"));
            }
        }
    }
    if let Some(max) = limits.pacing_percent {
        if error_percent.abs() > max || fallen {
            beyond.push(format!(
                "pacing {error_percent:+.3} % (fallen: {fallen}) beyond --max-pacing-percent {max}"
            ));
        }
    }
    if !beyond.is_empty() {
        anyhow::bail!("the server under load: {}", beyond.join("; "));
    }
    Ok(())
}

type Client<T> = std::thread::JoinHandle<Result<T>>;

/// `n` clients polling `GET /api/state` at 10 Hz until `deadline`; each returns its
/// latencies.
fn pollers(addr: SocketAddr, deadline: Instant, n: usize) -> Vec<Client<Vec<f64>>> {
    let get = raw(addr, "GET", "/api/state", "");
    (0..n)
        .map(|_| {
            let get = get.clone();
            client_at_10_hz(addr, deadline, move |_| get.clone())
        })
        .collect()
}

/// `n` clients alternating a Psi change and a pelvis push at 10 Hz until `deadline`.
fn writers(addr: SocketAddr, deadline: Instant, n: usize, psi: f64) -> Vec<Client<Vec<f64>>> {
    // Small enough to keep it walking: Psi within 0.02 of its value, 0.02 N s pushes.
    (0..n)
        .map(|w| {
            client_at_10_hz(addr, deadline, move |i| match (i + w) % 2 {
                0 => raw(
                    addr,
                    "PUT",
                    "/api/psi",
                    &format!(
                        r#"{{"psi": {}, "ramp_s": 0.2}}"#,
                        psi + if i % 4 == 0 { 0.02 } else { -0.02 }
                    ),
                ),
                _ => raw(
                    addr,
                    "POST",
                    "/api/perturb",
                    r#"{"body": "pelvis", "impulse": [0.02, 0.0]}"#,
                ),
            })
        })
        .collect()
}

/// `n` clients on `/api/stream` until `deadline`: the first never reads, the next `slow`
/// read 1 kB a second, the rest as fast as they can; each returns the bytes it read.
fn stream_readers(
    addr: SocketAddr,
    deadline: Instant,
    n: usize,
    slow: usize,
) -> Vec<Client<usize>> {
    (0..n)
        .map(|i| {
            std::thread::spawn(move || -> Result<usize> {
                let mut conn = std::net::TcpStream::connect(addr)?;
                conn.write_all(
                    format!("GET /api/stream HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes(),
                )?;
                if i == 0 {
                    // Never reads: holds its connection open to the end.
                    std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
                    return Ok(0);
                }
                conn.set_read_timeout(Some(Duration::from_secs(2)))?;
                let mut buf = vec![0u8; if i <= slow { 1024 } else { 64 * 1024 }];
                let mut bytes = 0;
                while Instant::now() < deadline {
                    bytes += conn.read(&mut buf)?;
                    if i <= slow {
                        std::thread::sleep(Duration::from_secs(1));
                    }
                }
                Ok(bytes)
            })
        })
        .collect()
}

/// The Rerun CLI connected to `url` as a viewer (saving to /dev/null), in its own process
/// group; None if it is not on the PATH.
fn rerun_viewer(url: &str) -> Result<Option<std::process::Child>> {
    Ok(std::process::Command::new("rerun")
        .args(["--connect", url])
        .args(["--save", "/dev/null", "--port", &free_port()?.to_string()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .process_group(0)
        .spawn()
        .ok())
}

/// A client sending the requests `next(i)` gives, one every 100 ms until `deadline`, on
/// its own thread; its latencies.
fn client_at_10_hz(
    addr: SocketAddr,
    deadline: Instant,
    next: impl Fn(usize) -> String + Send + 'static,
) -> std::thread::JoinHandle<Result<Vec<f64>>> {
    std::thread::spawn(move || {
        let mut lat = Vec::new();
        while Instant::now() < deadline {
            let ms = request(addr, &next(lat.len()))?;
            lat.push(ms);
            std::thread::sleep(
                Duration::from_millis(100).saturating_sub(Duration::from_secs_f64(ms * 1e-3)),
            );
        }
        Ok(lat)
    })
}

/// Resident memory of this process (kB), from /proc.
fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}
