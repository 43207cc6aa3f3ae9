//! Rerun logging: one logger, whatever the sink (live gRPC or an `.rrd` file). It reads the
//! simulation's public observation only, on two timelines (`sim_time`, and the `step`
//! sequence), decimated: the stick figure at ~60 Hz, the traces at a configurable rate
//! (default 200 Hz). Series names and colours are logged once, as static data.

use crate::output::blueprint::{self, Pane};
use crate::output::channels::{neuron_groups, Every, Neurons, Tracing, CHANNELS};
use felis_sim::LEGS;
use felis_sim::{Event, Push, Simulation};
use rerun::blueprint::components::ContainerKind;
use rerun::{Color, RecordingStream};

pub const TIMELINE: &str = "sim_time";
/// The simulation's step counter, as a sequence timeline.
pub const STEP_TIMELINE: &str = "step";
/// Stick-figure rate (Hz of simulated time).
pub const FIGURE_HZ: f64 = 60.0;

/// Left leg blue, right leg red, trunk dark gold: legible on the viewer's light and dark
/// themes alike.
/// (tests/viewer.rs finds the stick figure in a screenshot by these colours.)
const LEG_RGB: [[u8; 3]; 2] = [[0x1f, 0x77, 0xb4], [0xd6, 0x27, 0x28]];
const TRUNK_RGB: [u8; 3] = [0xb8, 0x86, 0x0b];
const GROUND_RGB: [u8; 3] = [0x88, 0x88, 0x88];
const COM_RGB: [u8; 3] = [0x94, 0x67, 0xbd];
const PUSH_RGB: [u8; 3] = [0xff, 0x7f, 0x0e];
/// Series colours, by position within a plot (the same muscle has the same colour in
/// every muscle plot); none of them is a leg's or the trunk's colour.
const SERIES_RGB: [[u8; 3]; 14] = [
    [0xff, 0x7f, 0x0e],
    [0x2c, 0xa0, 0x2c],
    [0x94, 0x67, 0xbd],
    [0x8c, 0x56, 0x4b],
    [0xe3, 0x77, 0xc2],
    [0x17, 0xbe, 0xcf],
    [0xbc, 0xbd, 0x22],
    [0xae, 0xc7, 0xe8],
    [0xff, 0xbb, 0x78],
    [0x98, 0xdf, 0x8a],
    [0xc5, 0xb0, 0xd5],
    [0xc4, 0x9c, 0x94],
    [0xf7, 0xb6, 0xd2],
    [0x9e, 0xda, 0xe5],
];

fn rgb(c: [u8; 3]) -> Color {
    Color::from_rgb(c[0], c[1], c[2])
}

/// Per-step gait figures, one point per completed step.
const GAIT_SERIES: [&str; 6] = [
    "stance (s)",
    "swing (s)",
    "period (s)",
    "duty",
    "AEP (m)",
    "PEP (m)",
];

/// What a recording says about itself: its name and properties, shown by the viewer.
pub struct About {
    pub name: String,
    /// The protocol that produced it (an experiment file's JSON), if any.
    pub experiment: Option<serde_json::Value>,
}

pub struct Logger {
    rec: RecordingStream,
    figure: Every,
    trace: Every,
    /// The traced neurons: entity path (`left/npg`, ...) and indices into the
    /// observation's neuron vector.
    neurons: Vec<(String, Vec<usize>)>,
    /// When to clear the perturbation arrow (simulated s).
    clear_arrow_at: Option<f64>,
}

/// Arrow lengths: metres per newton-second (impulses) and per newton (forces).
const ARROW_M_PER_NS: f64 = 0.1;
const ARROW_M_PER_N: f64 = 0.004;
/// How long an impulse's arrow stays (simulated s).
const IMPULSE_ARROW_S: f64 = 0.2;
/// The ground is drawn this far either side of the hip, with a tick every `TICK_M`, so
/// the view frames the cat and shows it walk.
const GROUND_HALF_M: f64 = 0.6;
const TICK_M: f64 = 0.1;
/// The figure's entities live under this path, in world coordinates (y up); its
/// transform flips y into the view's image coordinates (y down).
const WORLD: &str = "figure/world";

/// Name and colour an entity's series once (static): colours from the palette, starting at
/// `first` (entities that share a plot start at different places).
fn styled(
    rec: &RecordingStream,
    path: &str,
    names: &[String],
    first: usize,
) -> rerun::RecordingStreamResult<()> {
    rec.log_static(
        path,
        &rerun::SeriesLines::new()
            .with_names(names.iter().map(String::as_str))
            .with_colors(
                (first..first + names.len()).map(|i| rgb(SERIES_RGB[i % SERIES_RGB.len()])),
            ),
    )
}

/// This process's command line, its `--out` file written as `<this file>`: the same
/// inputs give the same recording wherever it is written (and a file may be renamed).
fn command_line() -> String {
    let mut args: Vec<String> = std::env::args().collect();
    for i in 0..args.len() {
        if args[i].starts_with("--out=") {
            args[i] = "--out=<this file>".into();
        } else if args[i] == "--out" && i + 1 < args.len() {
            args[i + 1] = "<this file>".into();
        }
    }
    serde_json::to_string(&args).expect("strings serialise")
}

fn text_values(fields: &[(&'static str, String)]) -> rerun::AnyValues {
    fields
        .iter()
        .fold(rerun::AnyValues::default(), |v, (k, s)| {
            v.with_component::<rerun::components::Text>(*k, [s.as_str()])
        })
}

/// Recording name and properties: who made it, from which inputs.
fn describe_recording(
    rec: &RecordingStream,
    p: &felis_sim::ParamSet,
    about: &About,
) -> rerun::RecordingStreamResult<()> {
    rec.send_recording_name(about.name.as_str())?;
    rec.send_property(
        "felis",
        &text_values(&[
            ("version", crate::output::provenance::VERSION.to_string()),
            (
                "git_revision",
                crate::output::provenance::GIT_REVISION.to_string(),
            ),
            ("command_line", command_line()),
        ]),
    )?;
    rec.send_property(
        "params",
        &text_values(&[
            ("name", p.name.clone()),
            ("hash", p.hash()),
            (
                "json",
                serde_json::to_string(p).expect("a parameter set serialises"),
            ),
        ]),
    )?;
    if let Some(e) = &about.experiment {
        rec.send_property("experiment", &text_values(&[("json", e.to_string())]))?;
    }
    Ok(())
}

impl Logger {
    /// Log the static parts (properties, series names and colours, figure frame,
    /// blueprint) and return the logger, for simulations of `params` (whose neurons are
    /// `neurons`, `Simulation::neuron_names`).
    pub fn new(
        rec: RecordingStream,
        params: &felis_sim::ParamSet,
        neurons: &[String],
        tracing: Tracing,
        about: &About,
    ) -> rerun::RecordingStreamResult<Self> {
        describe_recording(&rec, params, about)?;
        rec.log_static(WORLD, &rerun::Transform3D::from_scale([1.0f32, -1.0, 1.0]))?;
        let groups = neuron_groups(neurons, tracing.neurons == Neurons::All);
        for g in &groups {
            styled(&rec, &g.path, &g.series, 0)?;
        }
        for leg in LEGS {
            for c in &CHANNELS {
                styled(
                    &rec,
                    &format!("{leg}/{}", c.path),
                    &c.names(),
                    c.colour_from,
                )?;
            }
            rec.log_static(
                format!("{leg}/gait"),
                &rerun::SeriesPoints::new()
                    .with_names(GAIT_SERIES)
                    .with_colors((0..GAIT_SERIES.len()).map(|i| rgb(SERIES_RGB[i]))),
            )?;
        }
        styled(&rec, "drive/psi", &["Psi".to_string()], 0)?;
        styled(&rec, "drive/speed", &["support speed (m/s)".to_string()], 1)?;
        // Not plotted (it grows with the distance walked): there for `felis export`.
        styled(
            &rec,
            "drive/support_x",
            &["support position (m)".to_string()],
            2,
        )?;
        // The centre of mass relative to the hip horizontally (its absolute x grows with
        // the distance walked; the figure shows it), and its height.
        styled(
            &rec,
            "body/com",
            &["ahead of the hip (m)".to_string(), "height (m)".to_string()],
            2,
        )?;
        blueprint::send(&rec, &layout(), TIMELINE)?;
        Ok(Self {
            rec,
            figure: Every::new(FIGURE_HZ),
            trace: Every::new(tracing.hz),
            neurons: groups.into_iter().map(|g| (g.path, g.indices)).collect(),
            clear_arrow_at: None,
        })
    }

    /// A new simulation on the same stream (a reset): its parameter set in the properties,
    /// and the figure and traces due from its start.
    pub fn restart(&mut self, sim: &Simulation, about: &About) {
        let _ = describe_recording(&self.rec, sim.params(), about);
        self.figure.restart();
        self.trace.restart();
        self.clear_arrow_at = None;
    }

    /// Both timelines at simulated time `t` and step `step`.
    fn at(&self, t: f64, step: u64) {
        self.rec.set_duration_secs(TIMELINE, t);
        self.rec.set_time_sequence(STEP_TIMELINE, step as i64);
    }

    /// Show a perturbation as an arrow at the body's push point: an impulse (N s) for a
    /// moment, or a force (N) for its duration.
    fn log_perturbation(&mut self, sim: &Simulation, t: f64, body: &str, push: Push) {
        let Some(at) = sim.push_point(body) else {
            return;
        };
        let (v, scale, shown_s) = match push {
            Push::Impulse { impulse } => (impulse, ARROW_M_PER_NS, IMPULSE_ARROW_S),
            Push::Force { force, duration_s } => (force, ARROW_M_PER_N, duration_s),
        };
        self.at(t, sim.step_count());
        let _ = self.rec.log(
            format!("{WORLD}/perturbation"),
            &rerun::Arrows2D::from_vectors([[(v[0] * scale) as f32, (v[1] * scale) as f32]])
                .with_origins([[at[0] as f32, at[1] as f32]])
                .with_labels([body.to_string()])
                .with_colors([rgb(PUSH_RGB)]),
        );
        self.clear_arrow_at = Some(t + shown_s);
    }

    /// Log after a step: the step's events, and the figure and traces when due.
    pub fn log(&mut self, sim: &Simulation, events: &[Event]) {
        let t = sim.time();
        let step = sim.step_count();
        if self.clear_arrow_at.is_some_and(|c| t >= c) {
            self.clear_arrow_at = None;
            self.at(t, step);
            let _ = self
                .rec
                .log(format!("{WORLD}/perturbation"), &rerun::Clear::flat());
        }
        // Logging never stops the simulation: a failed log is dropped.
        for e in events {
            let (te, text) = describe(e);
            self.at(te, step);
            let _ = self.rec.log("events", &rerun::TextLog::new(text));
            if let Event::Push { t, body, push } = *e {
                self.log_perturbation(sim, t, body, push);
            }
            // A touch-down completes a step: log its figures.
            if let Event::TouchDown { leg, .. } = e {
                if let Some(s) = sim
                    .gait()
                    .steps(leg.index())
                    .last()
                    .filter(|s| s.t_start + s.figures.period_s >= te - 1e-9)
                {
                    let f = &s.figures;
                    let _ = self.rec.log(
                        format!("{}/gait", leg.name()),
                        &rerun::Scalars::new([
                            f.stance_s, f.swing_s, f.period_s, f.duty, f.aep_m, f.pep_m,
                        ]),
                    );
                }
            }
        }
        let figure = self.figure.due(t);
        let trace = self.trace.due(t);
        if !(figure || trace) {
            return;
        }
        let o = sim.observe();
        self.at(t, step);
        if figure {
            self.log_figure(&o);
        }
        if trace {
            for (path, idx) in &self.neurons {
                let v: Vec<f64> = idx.iter().map(|&i| o.neurons[i]).collect();
                let _ = self.rec.log(path.as_str(), &rerun::Scalars::new(v));
            }
            for (l, leg) in LEGS.iter().enumerate() {
                for c in &CHANNELS {
                    let _ = self.rec.log(
                        format!("{leg}/{}", c.path),
                        &rerun::Scalars::new((c.values)(&o.legs[l])),
                    );
                }
            }
            let _ = self.rec.log("drive/psi", &rerun::Scalars::new([o.psi]));
            let _ = self
                .rec
                .log("drive/support_x", &rerun::Scalars::new([o.support.x]));
            let _ = self
                .rec
                .log("drive/speed", &rerun::Scalars::new([o.support_speed]));
            let _ = self.rec.log(
                "body/com",
                &rerun::Scalars::new([o.com[0] - o.hip[0], o.com[1]]),
            );
        }
    }

    /// The stick figure in world coordinates: ground (with ticks, around the hip), trunk
    /// from the wheeled support to the hip, both legs, toes in contact, centre of mass.
    fn log_figure(&self, o: &felis_sim::Observation) {
        let p = |v: [f64; 2]| [v[0] as f32, v[1] as f32];
        let (x0, x1) = (o.hip[0] - GROUND_HALF_M, o.hip[0] + GROUND_HALF_M);
        let mut ground = vec![vec![p([x0, 0.0]), p([x1, 0.0])]];
        let mut k = (x0 / TICK_M).ceil();
        while k * TICK_M <= x1 {
            ground.push(vec![p([k * TICK_M, 0.0]), p([k * TICK_M, -0.01])]);
            k += 1.0;
        }
        let support = p([o.support.x, o.support.y]);
        let logs: [(&str, &dyn rerun::AsComponents); 4] = [
            (
                "ground",
                &rerun::LineStrips2D::new(ground)
                    .with_colors([rgb(GROUND_RGB)])
                    .with_radii([0.0015f32]),
            ),
            (
                "trunk",
                &rerun::LineStrips2D::new([[support, p(o.hip)]])
                    .with_colors([rgb(TRUNK_RGB)])
                    .with_radii([0.006f32]),
            ),
            (
                "support",
                &rerun::Points2D::new([support])
                    .with_colors([rgb(GROUND_RGB)])
                    .with_radii([0.012f32]),
            ),
            (
                "com",
                &rerun::Points2D::new([p(o.com)])
                    .with_colors([rgb(COM_RGB)])
                    .with_radii([0.005f32]),
            ),
        ];
        for (name, what) in logs {
            let _ = self.rec.log(format!("{WORLD}/{name}"), what);
        }
        let (mut toes, mut toe_colours) = (Vec::new(), Vec::new());
        for (l, leg) in LEGS.iter().enumerate() {
            let lo = &o.legs[l];
            let pts: Vec<[f32; 2]> = lo.points.iter().map(|&q| p(q)).collect();
            let _ = self.rec.log(
                format!("{WORLD}/{leg}"),
                &rerun::LineStrips2D::new([pts])
                    .with_colors([rgb(LEG_RGB[l])])
                    .with_radii([0.004f32]),
            );
            if lo.contact {
                toes.push(p(lo.points[3]));
                toe_colours.push(rgb(LEG_RGB[l]));
            }
        }
        let _ = self.rec.log(
            format!("{WORLD}/contacts"),
            &rerun::Points2D::new(toes)
                .with_colors(toe_colours)
                .with_radii([0.008f32]),
        );
    }

    /// Say in the recording's properties that the server stopped it, and why (the
    /// viewer shows it beside the set and the command line).
    pub fn mark_stopped(&self, reason: &str, t: f64, step: u64) {
        let _ = self.rec.send_property(
            "stopped",
            &text_values(&[
                ("reason", reason.to_string()),
                ("t_s", t.to_string()),
                ("step", step.to_string()),
            ]),
        );
    }

    /// Flush everything logged so far (a file sink then holds it all).
    pub fn flush(&self) {
        let _ = self.rec.flush_blocking();
    }
}

fn describe(e: &Event) -> (f64, String) {
    match e {
        Event::TouchDown { leg, t, toe_rel_x } => (
            *t,
            format!("{} touch-down, AEP {:+.3} m", leg.name(), toe_rel_x),
        ),
        Event::LiftOff { leg, t, toe_rel_x } => (
            *t,
            format!("{} lift-off, PEP {:+.3} m", leg.name(), toe_rel_x),
        ),
        Event::Phase { leg, t, phase } => (*t, format!("{} NPG phase {phase:?}", leg.name())),
        Event::Fall { t, reason } => (*t, format!("FALL: {reason:?}")),
        Event::Push { t, body, push } => (*t, format!("perturbation on {body}: {push}")),
    }
}

/// A time-series view of these entities.
fn plot(name: &str, paths: &[String]) -> Pane {
    Pane::view(
        "TimeSeries",
        name,
        "/",
        paths.iter().map(|p| format!("+ /{p}")).collect(),
    )
}

/// The stick figure on top, large; per leg a set of tabs (NPG, synergies and phase,
/// activations, forces, muscle lengths and velocities, joints, ground force, toe height,
/// steps); Psi, speed, centre of mass and events at the bottom. The side panels start
/// collapsed to leave the views the room; the time panel shows `sim_time`.
pub fn layout() -> Pane {
    const LEG_TABS: [(&str, &[&str]); 13] = [
        ("NPG neurons", &["npg"]),
        ("synergies and swing", &["synergies", "phase"]),
        ("activations", &["muscles/activation"]),
        ("muscle forces (N)", &["muscles/force"]),
        ("muscle lengths (L/L0)", &["muscles/length"]),
        ("muscle velocities (L0/s)", &["muscles/velocity"]),
        ("joints (deg)", &["joints/angle"]),
        ("joint velocities (deg/s)", &["joints/velocity"]),
        ("joint-stop torques (N m)", &["joints/limit_torque"]),
        ("ground force (N)", &["ground_force"]),
        ("toe height (m)", &["toe_height"]),
        (
            "steps: stance, swing, period (s), duty, AEP, PEP (m)",
            &["gait"],
        ),
        (
            "other neurons (--neurons all): MOSS, PFCM, MN, inputs",
            &["moss", "pfcm", "mn", "inputs"],
        ),
    ];
    let leg = |l: &str| {
        let tabs = LEG_TABS
            .iter()
            .map(|(name, paths)| {
                let paths: Vec<String> = paths.iter().map(|p| format!("{l}/{p}")).collect();
                plot(&format!("{l}: {name}"), &paths)
            })
            .collect();
        Pane::split(ContainerKind::Tabs, tabs).named(l)
    };
    Pane::split(
        ContainerKind::Vertical,
        vec![
            Pane::view("2D", "stick figure", "/figure", vec!["+ $origin/**".into()]),
            Pane::split(ContainerKind::Horizontal, vec![leg("left"), leg("right")]),
            Pane::split(
                ContainerKind::Horizontal,
                vec![
                    plot(
                        "Psi, speed (m/s), centre of mass (m)",
                        &["drive/psi".into(), "drive/speed".into(), "body/com".into()],
                    ),
                    Pane::view("TextLog", "events", "/events", vec!["+ $origin/**".into()]),
                ],
            ),
        ],
    )
    .with_shares(&[0.42, 0.4, 0.18])
}

/// A recording stream that writes an `.rrd` file, its recording id from `id`. Without
/// `flush_every`, chunks are cut by row count only (never by wall-clock ticks), so two
/// runs with the same inputs give files `rerun rrd compare` finds equal (`felis record`);
/// with it, data also reaches the file at least that often (wall time), which bounds what
/// a killed process loses (the live server's recordings).
pub fn file_stream(
    path: &std::path::Path,
    id: &str,
    flush_every: Option<std::time::Duration>,
) -> rerun::RecordingStreamResult<RecordingStream> {
    let batching = rerun::log::ChunkBatcherConfig {
        flush_tick: flush_every.unwrap_or(std::time::Duration::MAX),
        flush_num_bytes: u64::MAX,
        flush_num_rows: 1024,
        ..rerun::log::ChunkBatcherConfig::DEFAULT
    };
    rerun::RecordingStreamBuilder::new("felis")
        .recording_id(id)
        .batcher_config(batching)
        .save(path)
}

/// The live stream of `felis serve`: `--rerun-port`, `--rerun-memory-mb`, `--viewer-port`.
#[derive(clap::Args, Debug, Clone)]
pub struct LiveArgs {
    /// Port of the live Rerun gRPC stream on 127.0.0.1 (`rerun --connect
    /// rerun+http://127.0.0.1:PORT/proxy`); 0 = none. If a Rerun viewer already listens
    /// there (`rerun` started first), Felis streams into that viewer instead.
    #[arg(long = "rerun-port", default_value_t = DEFAULT_RERUN_PORT)]
    pub port: u16,
    /// History the stream keeps for viewers that connect late (MB): beyond it the oldest
    /// data is dropped (static data, such as series names and the blueprint, never is).
    #[arg(long = "rerun-memory-mb", default_value_t = DEFAULT_RERUN_MEMORY_MB)]
    pub memory_mb: u64,
    /// Port of the Rerun web viewer that Felis hosts on 127.0.0.1, opened on the live
    /// stream (the dashboard links to it); 0 = none.
    #[arg(long = "viewer-port", default_value_t = 9090)]
    pub viewer_port: u16,
    /// How long the live stream gathers rows into one chunk (ms of wall time): longer
    /// chunks reach a viewer later but cost it less to take in (a software-rendered viewer
    /// keeps up from about 250).
    #[arg(long = "rerun-chunk-ms", default_value_t = DEFAULT_LIVE_CHUNK_MS, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub chunk_ms: u64,
}

/// The live stream's default history (MB): about half an hour of the default traces.
pub const DEFAULT_RERUN_MEMORY_MB: u64 = 256;

/// How long the live stream gathers rows into one chunk by default (ms of wall time).
pub const DEFAULT_LIVE_CHUNK_MS: u64 = 50;

/// Rerun's own default: the port its viewer listens on and its SDKs serve or connect to.
pub const DEFAULT_RERUN_PORT: u16 = 9876;

/// The live stream and where to see it.
pub struct Live {
    pub rec: RecordingStream,
    /// The stream's gRPC address: where a Rerun viewer connects (`rerun --connect URL`),
    /// or, with `into_viewer`, the viewer Felis streams into.
    pub url: String,
    /// A viewer held the port when Felis started: Felis sends to it instead of serving.
    pub into_viewer: bool,
    /// The page of the web viewer Felis hosts, opened on the stream (its HTTP server runs
    /// as long as the process).
    pub viewer_url: Option<String>,
}

fn port_free(port: u16) -> bool {
    std::net::TcpListener::bind(("127.0.0.1", port)).is_ok()
}

/// The process that listens on TCP `port`, as (pid, name), read from Linux's /proc (the
/// listening socket's inode in /proc/net/tcp*, then the process with that socket open);
/// None where /proc cannot tell (another OS, another user's process).
pub fn port_holder(port: u16) -> Option<(u32, String)> {
    let inode = ["/proc/net/tcp", "/proc/net/tcp6"]
        .iter()
        .find_map(|table| {
            let text = std::fs::read_to_string(table).ok()?;
            text.lines().skip(1).find_map(|line| {
                let f: Vec<&str> = line.split_whitespace().collect();
                let local_port = u16::from_str_radix(f.get(1)?.rsplit(':').next()?, 16).ok()?;
                // State 0A: listening.
                (local_port == port && *f.get(3)? == "0A")
                    .then(|| f.get(9).map(|s| s.to_string()))?
            })
        })?;
    let socket = format!("socket:[{inode}]");
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: u32 = e.file_name().to_str()?.parse().ok()?;
        let open = std::fs::read_dir(e.path().join("fd"))
            .ok()?
            .flatten()
            .any(|fd| {
                std::fs::read_link(fd.path()).is_ok_and(|l| l.as_os_str() == socket.as_str())
            });
        let name = std::fs::read_to_string(e.path().join("comm")).ok()?;
        open.then(|| (pid, name.trim().to_string()))
    })
}

/// "PROGRAM (pid N)" of a port's holder, or "another program" where it cannot be told.
pub fn describe_holder(port: u16) -> String {
    port_holder(port).map_or("another program".into(), |(pid, name)| {
        format!("{name} (pid {pid})")
    })
}

/// Whether a Rerun gRPC server (a viewer, `rerun --serve-grpc`, another Felis stream)
/// listens on the loopback `port`: asked over gRPC-web (HTTP/1.1, which Rerun's server
/// accepts for its web viewer) for its message proxy's read stream with no request, it
/// answers with a gRPC content type; anything else (an HTTP server, a database) does not.
fn answers_rerun_grpc(port: u16) -> bool {
    use std::io::{Read, Write};
    let timeout = std::time::Duration::from_secs(2);
    let Ok(mut s) = std::net::TcpStream::connect_timeout(
        &(std::net::Ipv4Addr::LOCALHOST, port).into(),
        timeout,
    ) else {
        return false;
    };
    let _ = s.set_read_timeout(Some(timeout));
    let _ = s.set_write_timeout(Some(timeout));
    let request = format!(
        "POST /rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\ncontent-type: application/grpc-web+proto\r\ncontent-length: 0\r\nconnection: close\r\n\r\n"
    );
    if s.write_all(request.as_bytes()).is_err() {
        return false;
    }
    // The head is enough; the read stream may stay open.
    let mut head = Vec::new();
    let mut buf = [0u8; 1024];
    while !head.windows(4).any(|w| w == b"\r\n\r\n") && head.len() < 16 << 10 {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => head.extend_from_slice(&buf[..n]),
        }
    }
    String::from_utf8_lossy(&head).lines().any(|l| {
        l.to_ascii_lowercase()
            .starts_with("content-type: application/grpc")
    })
}

/// The live stream: served on 127.0.0.1 (with the web viewer beside it), or, if a viewer
/// already holds the port, sent into that viewer. Messages go to stderr.
pub fn live(a: &LiveArgs) -> anyhow::Result<Option<Live>> {
    if a.port == 0 {
        return Ok(None);
    }
    let grpc = format!("rerun+http://127.0.0.1:{}/proxy", a.port);
    // Chunks of 50 ms of wall time by default (Rerun's is 8 ms): at rate 1 a chunk then holds
    // ten trace rows, not one or two, and the stream and its history shrink accordingly.
    let builder = rerun::RecordingStreamBuilder::new("felis").batcher_config(
        rerun::log::ChunkBatcherConfig {
            flush_tick: std::time::Duration::from_millis(a.chunk_ms),
            ..rerun::log::ChunkBatcherConfig::DEFAULT
        },
    );
    if !port_free(a.port) {
        // Most likely a viewer started first (`rerun` listens on 9876): stream into it, if
        // it is one. Another Felis server's stream answers as a viewer would, but joining
        // it would mix two simulations in one recording.
        if let Some((pid, name)) = port_holder(a.port).filter(|(_, name)| name == "felis") {
            anyhow::bail!(
                "--rerun-port {}: the port is held by another Felis server ({name}, pid {pid}), whose stream this one would join; choose another --rerun-port, or give 0 for no stream",
                a.port
            );
        }
        if !answers_rerun_grpc(a.port) {
            anyhow::bail!(
                "--rerun-port {}: the port is held by something that is not a Rerun viewer (no Rerun gRPC answer there); start the viewer there, choose another port, or give 0 for no stream",
                a.port
            );
        }
        eprintln!(
            "felis: port {} is taken; streaming into the Rerun viewer there ({grpc})",
            a.port
        );
        let rec = builder.connect_grpc_opts(grpc.clone())?;
        return Ok(Some(Live {
            rec,
            url: grpc,
            into_viewer: true,
            viewer_url: None,
        }));
    }
    // Before the stream starts: a hosted viewer that cannot have its port is refused, not
    // left out in silence.
    if a.viewer_port != 0 && !port_free(a.viewer_port) {
        anyhow::bail!(
            "--viewer-port {}: the port is taken, by {}; choose another --viewer-port, or give 0 for no hosted viewer",
            a.viewer_port,
            describe_holder(a.viewer_port)
        );
    }
    // Loopback only, whatever the HTTP bind: the gRPC stream has no access control.
    let rec = builder.serve_grpc_opts(
        "127.0.0.1",
        a.port,
        rerun::ServerOptions {
            memory_limit: rerun::MemoryLimit::from_bytes(a.memory_mb << 20),
            ..Default::default()
        },
    )?;
    eprintln!("felis: rerun stream on {grpc}");
    let mut viewer_url = None;
    if a.viewer_port != 0 {
        let config = rerun::web_viewer::WebViewerConfig {
            bind_ip: "127.0.0.1".into(),
            web_port: a.viewer_port.into(),
            connect_to: vec![grpc.clone()],
            open_browser: false,
            ..Default::default()
        };
        match config.host_web_viewer() {
            Ok(server) => {
                let page = format!("{}/?url={}", server.server_url(), url_encode(&grpc));
                eprintln!("felis: rerun web viewer on {page}");
                server.detach();
                viewer_url = Some(page);
            }
            // The stream still works; only the hosted viewer is missing.
            Err(e) => eprintln!("felis: no web viewer on port {}: {e}", a.viewer_port),
        }
    }
    Ok(Some(Live {
        rec,
        url: grpc,
        into_viewer: false,
        viewer_url,
    }))
}

/// Percent-encoding of a URL for a query parameter (all but unreserved characters).
fn url_encode(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}
