//! The benches' server on loopback and their HTTP: free ports, the loop's options, a Rerun
//! stream, one request and its latency, the latency figures.

use crate::output::rerun_log;
use crate::serve::live::AUTO_START_S;
use crate::serve::{live, server};
use anyhow::{bail, Result};
use felis_sim::ParamSet;
use serde_json::json;
use std::io::{Read, Write};
use std::net::SocketAddr;
use std::time::Instant;

pub(super) fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// The loop's options at a rate, recording to `dir/TAG.rrd` if asked; no Rerun stream.
pub(super) fn loop_options(
    params: &ParamSet,
    psi: f64,
    rate: live::Rate,
    record: Option<(&str, &std::path::Path)>,
) -> live::Options {
    live::Options {
        params: params.clone(),
        set: Vec::new(),
        psi,
        rate,
        auto_start_s: Some(AUTO_START_S),
        rerun: None,
        record: record.map(|(tag, dir)| (tag.to_string(), dir.join(format!("{tag}.rrd")))),
        tracing: crate::output::channels::Tracing::default(),
        min_free_bytes: live::DEFAULT_MIN_FREE_BYTES,
    }
}

/// A live Rerun stream on a free port (nobody needs to connect to it).
pub(super) fn rerun_stream() -> Result<Option<rerun_log::Live>> {
    rerun_log::live(&rerun_log::LiveArgs {
        port: free_port()?,
        memory_mb: rerun_log::DEFAULT_RERUN_MEMORY_MB,
        viewer_port: 0,
        chunk_ms: rerun_log::DEFAULT_LIVE_CHUNK_MS,
    })
}

/// `felis serve`'s server on an ephemeral loopback port, stopped by `Server::stop`.
pub(super) fn serve_on_loopback(
    options: live::Options,
    dir: &std::path::Path,
    rerun: Option<rerun_log::Live>,
) -> Result<server::Server> {
    server::start(
        server::Start {
            live: options,
            bind: "127.0.0.1:0".into(),
            recordings_dir: dir.to_path_buf(),
            token: None,
            rerun,
            access_log: false,
        },
        std::future::pending(),
    )
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// One HTTP/1.1 request on a new loopback connection; its latency (ms), or an error if
/// the answer is not 200.
pub(super) fn request(addr: SocketAddr, raw: &str) -> Result<f64> {
    let c = Instant::now();
    let mut conn = std::net::TcpStream::connect(addr)?;
    conn.write_all(raw.as_bytes())?;
    let mut response = Vec::new();
    conn.read_to_end(&mut response)?;
    if !response.starts_with(b"HTTP/1.1 200") {
        bail!(
            "{} failed: {}",
            raw.lines().next().unwrap_or(""),
            String::from_utf8_lossy(&response)
        );
    }
    Ok(c.elapsed().as_secs_f64() * 1e3)
}

pub(super) fn raw(addr: SocketAddr, method: &str, path: &str, body: &str) -> String {
    format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
}

pub(super) fn latency_json(mut lat: Vec<f64>, wall: f64) -> serde_json::Value {
    lat.sort_by(f64::total_cmp);
    json!({"n": lat.len(), "requests_per_s": lat.len() as f64 / wall, "p50": percentile(&lat, 0.5), "p99": percentile(&lat, 0.99), "max": lat[lat.len() - 1]})
}
