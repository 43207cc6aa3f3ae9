//! `felis serve`: the bind rule, the simulation loop and the HTTP API started together,
//! and a graceful shutdown on SIGINT or SIGTERM that closes any recording, with a deadline
//! ([`SHUTDOWN_GRACE`]) after which connections still open are dropped.

use super::{api, conn, guard, live};
use crate::catalog::{load_params, SetArgs};
use crate::output::rerun_log;
use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::json;

#[derive(Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub bind: String,
    /// The descending drive Psi the loop starts with (PUT /api/psi changes it).
    #[arg(long, default_value_t = 0.25)]
    pub psi: f64,
    #[arg(long, default_value = felis_sim::params::DEFAULT_SET, help = crate::catalog::PARAMS_HELP)]
    pub params: String,
    #[command(flatten)]
    pub set: SetArgs,
    /// Simulated seconds per wall second, or `max`.
    #[arg(long, default_value = "1")]
    pub rate: String,
    /// Do not evoke the first step (POST /api/first-step does it).
    #[arg(long)]
    pub no_auto_start: bool,
    /// Record from the start to this `.rrd` file (in the recordings folder).
    #[arg(long)]
    pub record: Option<String>,
    #[command(flatten)]
    pub rerun: rerun_log::LiveArgs,
    /// Folder of the recordings made through the API.
    #[arg(long, default_value = "recordings")]
    pub recordings_dir: std::path::PathBuf,
    #[command(flatten)]
    pub tracing: crate::output::channels::Tracing,
    /// Bearer token for mutating requests and the stream (at least 16 characters).
    /// Required to bind to an address other than loopback.
    #[arg(long, env = "FELIS_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// A recording does not start with less free space (MB) in the recordings folder.
    #[arg(long, default_value_t = live::DEFAULT_MIN_FREE_BYTES >> 20)]
    pub min_free_mb: u64,
    /// A Host name the server answers to besides loopback names and the bound address
    /// (repeatable; `*`: any). Other Host headers get 403 (against DNS rebinding).
    #[arg(long = "allow-host", value_name = "NAME")]
    pub allow_hosts: Vec<String>,
    /// An Origin (`scheme://host[:port]`) allowed to send requests that change state
    /// besides the server's own (repeatable; `*`: any). Others get 403.
    #[arg(long = "allow-origin", value_name = "ORIGIN")]
    pub allow_origins: Vec<String>,
    /// One line per request on stderr: method, path (without the query), status, latency.
    #[arg(long)]
    pub access_log: bool,
}

/// The bind rule: loopback is open to this machine's users only; any other address
/// needs a token (of at least 16 characters).
fn check_access(bind: &str, token: Option<&str>) -> Result<()> {
    use std::net::ToSocketAddrs;
    if let Some(t) = token {
        if t.len() < 16 {
            bail!("--token / FELIS_TOKEN must be at least 16 characters");
        }
        return Ok(());
    }
    let addrs: Vec<_> = bind
        .to_socket_addrs()
        .with_context(|| format!("--bind {bind}: not an address"))?
        .collect();
    if let Some(a) = addrs.iter().find(|a| !a.ip().is_loopback()) {
        bail!("--bind {bind} ({a}) is not loopback: give --token (or FELIS_TOKEN) so that only token holders can drive the simulation");
    }
    Ok(())
}

/// `felis serve`: the server, until SIGINT or SIGTERM.
pub fn main(a: ServeArgs) -> Result<()> {
    check_access(&a.bind, a.token.as_deref())?;
    // Rerun's SDK reports a failed write of a recording only through its log: errors go to
    // stderr (more with RUST_LOG), and the loop reads them to stop the recording.
    let filter = rerun::external::re_log::log_filter_from_env_or_default("error");
    rerun::external::re_log::setup_logging_with_filter(&filter);
    let params = load_params(&a.params)?;
    // Refused here, before the port and the Rerun stream are taken (the loop applies them).
    a.set.apply(params.clone())?;
    if !felis_sim::sim::psi_ok(a.psi) {
        bail!("--psi must be in [0, 1]");
    }
    a.tracing.check(params.sim.dt_ms.value * 1e-3)?;
    let rate = match a.rate.parse::<f64>() {
        Ok(x) => api::parse_rate(&json!(x)),
        Err(_) => api::parse_rate(&json!(a.rate)),
    }
    .map_err(|e| anyhow::anyhow!("--rate: {e}"))?;
    let record = match &a.record {
        None => None,
        Some(file) => {
            let name = file.strip_suffix(".rrd").unwrap_or(file);
            api::check_recording_name(name).map_err(|e| anyhow::anyhow!("--record: {e}"))?;
            Some((
                name.to_string(),
                a.recordings_dir.join(format!("{name}.rrd")),
            ))
        }
    };
    // Before the Rerun stream starts (and prints where it is): a taken HTTP port is the
    // first and only thing said.
    check_free(&a.bind)?;
    let server = start_with(
        Start {
            live: live::Options {
                params,
                set: a.set.set.clone(),
                psi: a.psi,
                rate,
                auto_start_s: (!a.no_auto_start).then_some(live::AUTO_START_S),
                rerun: None,
                record,
                tracing: a.tracing,
                min_free_bytes: a.min_free_mb << 20,
            },
            bind: a.bind,
            recordings_dir: a.recordings_dir,
            token: a.token,
            rerun: rerun_log::live(&a.rerun)?,
            access_log: a.access_log,
        },
        &a.allow_hosts,
        &a.allow_origins,
        shutdown_signal(),
    )?;
    // Scripts and tests read the actual address (the port may be 0 = ephemeral).
    println!("felis: listening on http://{}", server.addr);
    use std::io::Write;
    let _ = std::io::stdout().flush();
    server.wait()?;
    eprintln!("felis: shut down");
    Ok(())
}

/// Whether `--bind` can be bound; if its port is taken, an error that names it and says
/// whether another Felis server holds it (it answers `GET /api/info`).
fn check_free(bind: &str) -> Result<()> {
    use std::io::{Read, Write};
    let Err(e) = std::net::TcpListener::bind(bind) else {
        return Ok(());
    };
    if e.kind() != std::io::ErrorKind::AddrInUse {
        return Err(e).with_context(|| format!("--bind {bind}"));
    }
    let felis = (|| {
        let addr = std::net::ToSocketAddrs::to_socket_addrs(bind)
            .ok()?
            .next()?;
        let t = std::time::Duration::from_millis(500);
        let mut c = std::net::TcpStream::connect_timeout(&addr, t).ok()?;
        c.set_read_timeout(Some(t)).ok()?;
        c.write_all(b"GET /api/info HTTP/1.0\r\nHost: localhost\r\n\r\n")
            .ok()?;
        let mut answer = String::new();
        let _ = c.take(64 << 10).read_to_string(&mut answer);
        Some(answer.contains("\"token_required\""))
    })()
    .unwrap_or(false);
    let port = std::net::ToSocketAddrs::to_socket_addrs(bind)
        .ok()
        .and_then(|mut a| a.next())
        .map_or(0, |a| a.port());
    let holder = if felis {
        "another Felis server".to_string()
    } else {
        crate::output::rerun_log::describe_holder(port)
    };
    anyhow::bail!(
        "--bind {bind}: the port is taken, by {holder} (stop it, or choose another --bind)"
    )
}

/// What a server starts with: the loop's options (its Rerun stream is the one given
/// here), where to listen, and what the API serves.
pub struct Start {
    pub live: live::Options,
    pub bind: String,
    pub recordings_dir: std::path::PathBuf,
    pub token: Option<String>,
    pub rerun: Option<rerun_log::Live>,
    /// One line per request on stderr.
    pub access_log: bool,
}

/// A running server: the simulation thread and the HTTP API on its own runtime (two
/// workers).
pub struct Server {
    pub live: live::Live,
    pub addr: std::net::SocketAddr,
    rt: tokio::runtime::Runtime,
    sim_thread: std::thread::JoinHandle<()>,
    served: tokio::task::JoinHandle<std::io::Result<()>>,
}

/// After shutdown begins, connections still open this long (wall time) are dropped: a
/// client that stopped reading its stream, or a request half sent, cannot hold the
/// process.
pub const SHUTDOWN_GRACE: std::time::Duration = std::time::Duration::from_secs(3);

/// Start the loop and serve the API on `bind` until `shutdown` completes: `felis serve`
/// and the benches start the same server (loopback names only).
pub fn start(
    s: Start,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<Server> {
    start_with(s, &[], &[], shutdown)
}

/// [`start`], also answering to the Host names and Origins given (`--allow-host`,
/// `--allow-origin`).
pub fn start_with(
    s: Start,
    allow_hosts: &[String],
    allow_origins: &[String],
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<Server> {
    let (live, sim_thread) = live::spawn(live::Options {
        rerun: s.rerun.as_ref().map(|l| l.rec.clone()),
        ..s.live
    })?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let listener = rt
        .block_on(tokio::net::TcpListener::bind(&s.bind))
        .with_context(|| format!("binding {}", s.bind))?;
    let addr = listener.local_addr()?;
    conn::raise_open_file_limit();
    let limit = conn::connection_limit();
    let app = api::router(api::AppState {
        live: live.clone(),
        recordings_dir: s.recordings_dir,
        access: std::sync::Arc::new(guard::Access::new(
            s.token.as_deref().map(std::sync::Arc::from),
            allow_hosts,
            allow_origins,
            addr,
        )),
        rerun_url: s.rerun.as_ref().map(|l| l.url.clone()),
        rerun_into_viewer: s.rerun.as_ref().is_some_and(|l| l.into_viewer),
        viewer_url: s.rerun.as_ref().and_then(|l| l.viewer_url.clone()),
        access_log: s.access_log,
    });
    // At shutdown, stop the loop first: that ends the event streams (their snapshot
    // channel closes), which graceful shutdown would otherwise wait for forever.
    // Connections still open SHUTDOWN_GRACE after that are dropped with the runtime.
    let stop = live.stop.clone();
    let served = rt.spawn(async move {
        let (began, deadline) = tokio::sync::oneshot::channel::<()>();
        let serve = conn::serve(listener, app, limit, async move {
            shutdown.await;
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            let _ = began.send(());
        });
        tokio::select! {
            _ = serve => Ok(()),
            _ = async {
                let _ = deadline.await;
                tokio::time::sleep(SHUTDOWN_GRACE).await;
            } => {
                eprintln!(
                    "felis: connections still open {} s after shutdown began: dropped",
                    SHUTDOWN_GRACE.as_secs()
                );
                Ok(())
            }
        }
    });
    Ok(Server {
        live,
        addr,
        rt,
        sim_thread,
        served,
    })
}

impl Server {
    /// Serve until the shutdown future completes and the connections end (at most
    /// [`SHUTDOWN_GRACE`] more), then stop the loop (it closes any recording), whatever
    /// connections are still open.
    pub fn wait(self) -> Result<()> {
        let served = self.rt.block_on(self.served);
        Self::finish(self.live, self.sim_thread, self.rt);
        Ok(served??)
    }

    /// Stop now: the loop, then the runtime and its connections.
    pub fn stop(self) {
        Self::finish(self.live, self.sim_thread, self.rt);
    }

    fn finish(
        live: live::Live,
        sim_thread: std::thread::JoinHandle<()>,
        rt: tokio::runtime::Runtime,
    ) {
        live.shut_down(sim_thread);
        rt.shutdown_timeout(std::time::Duration::from_secs(1));
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
}
