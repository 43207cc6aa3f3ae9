//! The routes that read: state, metrics, set, session, the event stream, info, the
//! health probes and the limits.

use super::*;

#[utoipa::path(get, path = "/api/state", operation_id = "getState", summary = "Read the latest state", responses((status = 200, description = "the latest state: time, Psi, rate, pause, recording, status, the support, each leg and the stick figure", body = crate::serve::live::State)))]
pub(super) async fn state(State(st): State<AppState>) -> Response {
    let json = st.live.snapshot.borrow().state_json.clone();
    (
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        json.to_string(),
    )
        .into_response()
}

#[utoipa::path(get, path = "/api/metrics", operation_id = "getMetrics", summary = "Read the gait figures and the recent steps", responses((status = 200, description = "gait figures (means and step-to-step SD) over the steps after the 5 s warm-up of `felis run`, and the last steps of each leg", body = crate::serve::live::Metrics)))]
pub(super) async fn metrics(State(st): State<AppState>) -> Json<crate::serve::live::Metrics> {
    Json(st.live.snapshot.borrow().metrics.clone())
}

#[utoipa::path(get, path = "/api/params", operation_id = "getParams", summary = "Read the running parameter set", responses((status = 200, description = "the running parameter set, in the parameter file's format (sim/params/README.md)", body = Object)))]
pub(super) async fn params(State(st): State<AppState>) -> Json<ParamSet> {
    Json(ParamSet::clone(&st.live.snapshot.borrow().session.params))
}

/// An embedded parameter set.
#[derive(serde::Serialize, ToSchema, Clone)]
pub(super) struct SetInfo {
    /// What `POST /api/reset`'s `params` and `--params` take.
    name: &'static str,
    description: String,
}

/// The embedded sets, and which is the default.
#[derive(serde::Serialize, ToSchema, Clone)]
pub(super) struct Sets {
    /// The set `felis serve` runs without `--params`.
    default: &'static str,
    sets: Vec<SetInfo>,
}

#[utoipa::path(get, path = "/api/sets", operation_id = "listParameterSets", summary = "List the embedded parameter sets", responses((status = 200, description = "the embedded parameter sets a reset can name (`POST /api/reset`'s `params`), with their descriptions, in the order `felis params` knows them; the running set is `GET /api/state`'s `params`, `params_hash`, `params_base` and `set`", body = Sets)))]
pub(super) async fn sets() -> Json<Sets> {
    static SETS: std::sync::OnceLock<Sets> = std::sync::OnceLock::new();
    Json(
        SETS.get_or_init(|| Sets {
            default: felis_sim::params::DEFAULT_SET,
            sets: felis_sim::params::EMBEDDED
                .iter()
                .map(|&(name, _)| SetInfo {
                    name,
                    description: ParamSet::named(name)
                        .expect("an embedded set loads")
                        .description,
                })
                .collect(),
        })
        .clone(),
    )
}

#[utoipa::path(get, path = "/api/session", operation_id = "getSession", summary = "Read the session as a replayable protocol", responses((status = 200, description = "the session since the start or the last reset as an experiment file (sim/experiments/README.md): the parameter set, the Psi it began with, and every input (Psi, first step, push) at the step it applied, as `t_s` = step x dt; `felis run --experiment` of it steps through the same states and gives the same gait figures as `GET /api/metrics` at the same step", body = Object), (status = 409, description = "not replayable: nothing has run yet, longer than an experiment may last, or too many inputs", body = ErrorBody)))]
pub(super) async fn session(State(st): State<AppState>) -> Result<Json<Value>, ApiError> {
    let snap = st.live.snapshot.borrow().clone();
    let e = snap
        .session
        .experiment(snap.state.step)
        .map_err(|e| ApiError::new(StatusCode::CONFLICT, e, None))?;
    Ok(Json(e.to_json()))
}

/// Snapshots are streamed at this rate at most.
pub(super) const STREAM_HZ: u64 = 30;

/// Server-Sent Events: `snapshot` (the state, at most 30 Hz) and `event` (every gait or
/// fall event, with its number as the SSE `id`). A client that reconnects with
/// `Last-Event-ID` (as EventSource does) first gets the events after it that the server
/// still keeps (the last 1,024). A slow client skips snapshots (only the latest is kept)
/// and, past the broadcast buffer, events; it never holds up the simulation. The stream
/// ends when the simulation loop stops (server shutdown).
#[utoipa::path(get, path = "/api/stream", operation_id = "streamEvents", summary = "Stream snapshots and gait events (Server-Sent Events)", security((), ("bearer" = [])), params(("Last-Event-ID" = Option<String>, Header, description = "the id of the last `event` received: the stream first sends the kept events after it")), responses((status = 200, description = "`snapshot` events (the state, as `GET /api/state`, <= 30 Hz) and `event` events (touch_down, lift_off, phase, push, fall; each with its number as `id`)", content_type = "text/event-stream"), (status = 401, description = "a token is configured and this request lacks it (header or `access_token`)", body = ErrorBody)))]
pub(super) async fn stream(
    State(st): State<AppState>,
    headers: axum::http::HeaderMap,
) -> Sse<impl tokio_stream::Stream<Item = Result<SseEvent, std::convert::Infallible>>> {
    use tokio_stream::wrappers::{BroadcastStream, IntervalStream};
    use tokio_stream::StreamExt;
    let snap = st.live.snapshot.clone();
    let ticks = IntervalStream::new(tokio::time::interval(std::time::Duration::from_millis(
        1000 / STREAM_HZ,
    )))
    .map(move |_| {
        let data = snap.borrow().state_json.clone();
        Ok(SseEvent::default().event("snapshot").data(&*data))
    });
    // An id that does not parse resumes nothing: the stream starts now.
    let last_id = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    let (missed, live) = st.live.events.subscribe_after(last_id);
    let sse = |n: crate::serve::live::Numbered| {
        Ok(SseEvent::default()
            .event("event")
            .id(n.id.to_string())
            .data(&*n.data))
    };
    let events = tokio_stream::iter(missed)
        .map(sse)
        // Lagged: skip what was missed.
        .chain(BroadcastStream::new(live).filter_map(move |e| e.ok().map(sse)));
    // End once the simulation loop has stopped (its snapshot channel closed), so that a
    // shutdown need not wait for clients that never hang up.
    let alive = st.live.snapshot.clone();
    Sse::new(
        ticks
            .merge(events)
            .take_while(move |_| alive.has_changed().is_ok()),
    )
    .keep_alive(KeepAlive::default())
}

/// How to reach the server's other outputs.
#[derive(serde::Serialize, ToSchema)]
pub(super) struct Info {
    /// The live Rerun stream's gRPC address (null if off).
    rerun_url: Option<String>,
    /// Felis streams into a viewer that already listened there instead of serving it.
    rerun_into_viewer: bool,
    /// The Rerun web viewer the server hosts, opened on the stream (null if none).
    viewer_url: Option<String>,
    /// Whether mutating requests and the stream need a bearer token.
    token_required: bool,
}

#[utoipa::path(get, path = "/api/info", operation_id = "getInfo", summary = "Read where the Rerun stream, the viewer and the dashboard are", responses((status = 200, body = Info)))]
pub(super) async fn info(State(st): State<AppState>) -> Json<Info> {
    Json(Info {
        rerun_url: st.rerun_url.clone(),
        rerun_into_viewer: st.rerun_into_viewer,
        viewer_url: st.viewer_url.clone(),
        token_required: st.access.token.is_some(),
    })
}

#[derive(serde::Serialize, ToSchema)]
pub(super) struct Health {
    ok: bool,
    /// `stepping`, `idle` (paused or fallen), `stuck` (no progress for longer than 2 s
    /// while it should step) or `stopped` (the loop has ended).
    #[schema(value_type = String)]
    simulation: &'static str,
    /// Wall time since the loop last made progress (s).
    since_progress_s: f64,
}

/// The loop as the probes see it.
pub(super) fn health(st: &AppState) -> (LoopHealth, Health) {
    let h = st.live.heartbeat.health();
    let stopped = st.live.snapshot.has_changed().is_err();
    let simulation = match h {
        _ if stopped => "stopped",
        LoopHealth::Stepping => "stepping",
        LoopHealth::Idle => "idle",
        LoopHealth::Stuck => "stuck",
    };
    let ok = !stopped && h != LoopHealth::Stuck;
    let body = Health {
        ok,
        simulation,
        since_progress_s: st.live.heartbeat.age().as_secs_f64(),
    };
    (if stopped { LoopHealth::Stuck } else { h }, body)
}

pub(super) fn probe_answer(ok: bool, body: Health) -> (StatusCode, Json<Health>) {
    let status = if ok {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(Health { ok, ..body }))
}

#[utoipa::path(get, path = "/healthz", operation_id = "checkHealth", summary = "Check that the server serves and its loop is alive", responses((status = 200, description = "serving, and the simulation loop alive (stepping, or paused or fallen)", body = Health), (status = 503, description = "the loop has made no progress for longer than 2 s while it should step, or has stopped", body = Health)))]
pub(super) async fn healthz(State(st): State<AppState>) -> (StatusCode, Json<Health>) {
    let (h, body) = health(&st);
    probe_answer(h != LoopHealth::Stuck, body)
}

#[utoipa::path(get, path = "/readyz", operation_id = "checkReady", summary = "Check that the simulation steps", responses((status = 200, description = "serving and stepping", body = Health), (status = 503, description = "not stepping: paused, fallen, stuck or stopped", body = Health)))]
pub(super) async fn readyz(State(st): State<AppState>) -> (StatusCode, Json<Health>) {
    let (h, body) = health(&st);
    probe_answer(h == LoopHealth::Stepping, body)
}

#[utoipa::path(get, path = "/api/limits", operation_id = "getLimits", summary = "Read every numeric input bound", responses((status = 200, description = "every numeric input bound", body = Limits)))]
pub(super) async fn limits() -> Json<Limits> {
    Json(live_limits())
}

/// Every numeric input bound (`GET /api/limits`).
#[derive(serde::Serialize, ToSchema)]
pub struct Limits {
    /// [min, max] of Psi.
    psi: [f64; 2],
    /// Largest impulse component (N s).
    impulse_n_s_max: f64,
    /// Largest force component (N).
    force_n_max: f64,
    /// Longest force (s).
    force_duration_s_max: f64,
    /// Shortest force (s).
    force_duration_s_min: f64,
    /// Longest Psi ramp (s).
    ramp_s_max: f64,
    /// Impulses waiting for the next step at most (more: 429).
    impulses_queued_max: usize,
    /// Forces acting at once at most (more: 429).
    forces_active_max: usize,
    /// A reset's set: [min, max] of each bounded value of its `sim` section.
    #[schema(value_type = Object)]
    params: Value,
    /// A reset's probe: wall time (ms) and the real-time factor it must reach.
    reset_probe_ms: u64,
    reset_realtime_factor_min: f64,
    /// A reset's `set`: overrides at most, and characters of each at most.
    reset_set_max: usize,
    reset_set_chars_max: usize,
    /// [min, max] of a numeric rate.
    rate: [f64; 2],
    /// Largest request body (bytes).
    body_bytes_max: usize,
    /// Connections open at once at most (more are closed at once).
    connections_max: usize,
    /// A connection that sends no whole request head for this long is closed (s).
    head_timeout_s: f64,
}

/// Every bound, from the constants the server checks against.
pub fn live_limits() -> Limits {
    Limits {
        psi: [*PSI_RANGE.start(), *PSI_RANGE.end()],
        impulse_n_s_max: limits::MAX_IMPULSE,
        force_n_max: limits::MAX_FORCE,
        force_duration_s_max: limits::MAX_FORCE_DURATION,
        force_duration_s_min: bounds::FORCE_DURATION_S_MIN,
        ramp_s_max: bounds::RAMP_S_MAX,
        impulses_queued_max: bounds::MAX_QUEUED_IMPULSES,
        forces_active_max: bounds::MAX_ACTIVE_FORCES,
        params: bounds::param_bounds_json(),
        reset_probe_ms: bounds::PROBE_BUDGET.as_millis() as u64,
        reset_realtime_factor_min: bounds::PROBE_MIN_FACTOR,
        reset_set_max: bounds::MAX_SET_OVERRIDES,
        reset_set_chars_max: bounds::MAX_SET_CHARS,
        rate: [RATE_RANGE.0, RATE_RANGE.1],
        body_bytes_max: MAX_BODY_BYTES,
        connections_max: conn::connection_limit(),
        head_timeout_s: conn::HEAD_TIMEOUT.as_secs_f64(),
    }
}
