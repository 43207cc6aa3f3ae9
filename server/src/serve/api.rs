//! The HTTP/JSON API. Handlers stay thin: parse and validate, send a command to the
//! simulation thread, answer. Every error is `{"error": "...", "field": "..."}` with a 4xx
//! status (5xx only if the simulation thread is gone).

use crate::serve::guard::Access;
use crate::serve::live::{Command, CommandError, Live, LoopHealth, Prepared, Rate, RATE_RANGE};
use crate::serve::{bounds, conn};
use axum::extract::{DefaultBodyLimit, FromRequest, Request, State};
use axum::http::StatusCode;
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::{Json, Router};
use felis_sim::sim::{limits, InputError, Push, PSI_RANGE};
use felis_sim::{Input, Leg, ParamSet};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::sync::Arc;
use utoipa::{OpenApi, ToSchema};
use utoipa_axum::router::OpenApiRouter;

/// Largest request body accepted (a full parameter set is about 70 kB).
pub const MAX_BODY_BYTES: usize = 256 * 1024;

#[derive(Clone)]
pub struct AppState {
    pub live: Live,
    pub recordings_dir: std::path::PathBuf,
    /// Who may use the API: the Host, Origin, token and Content-Type rules (`guard`).
    pub access: Arc<Access>,
    /// The live Rerun stream's URL, if the server streams one.
    pub rerun_url: Option<String>,
    /// The stream goes into a viewer that held the port, instead of being served.
    pub rerun_into_viewer: bool,
    /// The page of the Rerun web viewer the server hosts, opened on the stream.
    pub viewer_url: Option<String>,
    /// One line per request on stderr (`--access-log`).
    pub access_log: bool,
}

/// An API error: status, message, and the offending field if there is one.
#[derive(Debug)]
pub struct ApiError {
    status: StatusCode,
    error: String,
    field: Option<String>,
}

impl ApiError {
    pub fn new(status: StatusCode, error: impl Into<String>, field: Option<&str>) -> Self {
        Self {
            status,
            error: error.into(),
            field: field.map(str::to_string),
        }
    }
    fn invalid(field: &str, error: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, error, Some(field))
    }
}

impl From<InputError> for ApiError {
    fn from(e: InputError) -> Self {
        Self::invalid(e.field, e.message)
    }
}

impl From<CommandError> for ApiError {
    fn from(e: CommandError) -> Self {
        match e {
            CommandError::Input(e) => e.into(),
            CommandError::TooMany(e) => {
                Self::new(StatusCode::TOO_MANY_REQUESTS, e.message, Some(e.field))
            }
            CommandError::Conflict(m) => Self::new(StatusCode::CONFLICT, m, None),
            // 507: the request is fine, the recordings folder cannot store it.
            CommandError::Storage(m) => Self::new(StatusCode::INSUFFICIENT_STORAGE, m, None),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (
            self.status,
            Json(json!({"error": self.error, "field": self.field})),
        )
            .into_response()
    }
}

/// A JSON body parsed strictly (unknown fields refused), with errors naming the field.
pub struct Body<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for Body<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        let bytes = axum::body::Bytes::from_request(req, state)
            .await
            .map_err(|e| {
                ApiError::new(
                    e.status(),
                    format!("unreadable body: {}", e.body_text()),
                    None,
                )
            })?;
        let text = if bytes.is_empty() {
            &b"{}"[..]
        } else {
            &bytes[..]
        };
        // serde would read a struct from an array too; bodies are objects.
        let first = text.iter().find(|b| !b.is_ascii_whitespace());
        if first.is_some_and(|b| *b != b'{') && serde_json::from_slice::<Value>(text).is_ok() {
            return Err(ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "the body must be a JSON object",
                None,
            ));
        }
        let mut de = serde_json::Deserializer::from_slice(text);
        let value = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let field = Some(felis_sim::params::field_path(&path, &inner.to_string()))
                .filter(|f| !f.is_empty());
            let status = if inner.is_syntax() || inner.is_eof() {
                StatusCode::BAD_REQUEST
            } else {
                StatusCode::UNPROCESSABLE_ENTITY
            };
            ApiError {
                status,
                error: inner.to_string(),
                field,
            }
        })?;
        de.end().map_err(|e| {
            ApiError::new(StatusCode::BAD_REQUEST, format!("trailing data: {e}"), None)
        })?;
        Ok(Body(value))
    }
}

async fn send(st: &AppState, cmd: Command) -> Result<Json<Applied>, ApiError> {
    let reply = st
        .live
        .send(cmd)
        .await
        .map_err(|e| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, e, None))?;
    let step = reply?;
    Ok(Json(Applied {
        applied_at_step: step,
        ok: true,
    }))
}

fn finite(field: &str, v: f64) -> Result<f64, ApiError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ApiError::invalid(field, "must be a finite number"))
    }
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct PsiReq {
    /// Descending drive, in [0, 1].
    psi: f64,
    /// Ramp linearly to `psi` over this time (s, in [0, 3600]; 0 = at once).
    #[serde(default)]
    ramp_s: f64,
}

/// The Psi of this moment (a ramp moves it step by step) and the simulated time it holds at.
#[derive(Serialize, ToSchema)]
struct PsiNow {
    psi: f64,
    /// Simulated time (s).
    t: f64,
}

#[utoipa::path(get, path = "/api/psi", responses((status = 200, description = "the descending drive Psi now (during a ramp, the ramped value), where PUT sets it", body = PsiNow)))]
async fn get_psi(State(st): State<AppState>) -> Json<PsiNow> {
    let snap = st.live.snapshot.borrow();
    Json(PsiNow {
        psi: snap.state.psi,
        t: snap.state.t,
    })
}

#[utoipa::path(put, path = "/api/psi", request_body = PsiReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
async fn put_psi(
    State(st): State<AppState>,
    Body(r): Body<PsiReq>,
) -> Result<Json<Applied>, ApiError> {
    let ramp_s = finite("ramp_s", r.ramp_s)?;
    if ramp_s > bounds::RAMP_S_MAX {
        return Err(ApiError::invalid(
            "ramp_s",
            format!("must be in [0, {}] s", bounds::RAMP_S_MAX),
        ));
    }
    let input = Input::Psi {
        psi: finite("psi", r.psi)?,
        ramp_s,
    };
    send(&st, Command::Input(input)).await
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct LegReq {
    /// `left` or `right`.
    leg: String,
}

#[utoipa::path(post, path = "/api/first-step", request_body = LegReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
async fn first_step(
    State(st): State<AppState>,
    Body(r): Body<LegReq>,
) -> Result<Json<Applied>, ApiError> {
    let leg = Leg::parse(&r.leg)
        .ok_or_else(|| ApiError::invalid("leg", "must be \"left\" or \"right\""))?;
    send(&st, Command::Input(Input::FirstStep { first_step: leg })).await
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct PerturbReq {
    /// `support`, `spine`, `pelvis`, or `<left|right>/<thigh|shank|foot>`.
    body: String,
    /// Impulse (N s, x forward, y up), at most 2 N s; or give `force` and `duration_s`.
    impulse: Option<[f64; 2]>,
    /// Force (N), at most 50 N.
    force: Option<[f64; 2]>,
    /// Duration of the force (s), in [0.001, 10].
    duration_s: Option<f64>,
}

#[utoipa::path(post, path = "/api/perturb", request_body = PerturbReq, responses((status = 200, body = Applied), (status = 429, description = "too many pushes in flight (impulses waiting for the next step, or forces acting; `GET /api/limits`); `field` names `impulse` or `force`", body = ErrorBody), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
async fn perturb(
    State(st): State<AppState>,
    Body(r): Body<PerturbReq>,
) -> Result<Json<Applied>, ApiError> {
    let push = Push::from_fields(r.impulse, r.force, r.duration_s)?;
    if let Push::Force { duration_s, .. } = push {
        // Shorter would still act for a whole step (NaN is the simulation's to refuse).
        if duration_s < bounds::FORCE_DURATION_S_MIN {
            return Err(ApiError::invalid(
                "duration_s",
                format!(
                    "must be in [{}, {}] s",
                    bounds::FORCE_DURATION_S_MIN,
                    limits::MAX_FORCE_DURATION
                ),
            ));
        }
    }
    send(&st, Command::Input(Input::Push { body: r.body, push })).await
}

/// No fields: `{}` or an empty body, sent as `application/json` as every request that
/// changes state is.
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct EmptyReq {}

#[utoipa::path(post, path = "/api/pause", request_body = EmptyReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 422, description = "a field given (there are none)", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
async fn pause(
    State(st): State<AppState>,
    Body(EmptyReq {}): Body<EmptyReq>,
) -> Result<Json<Applied>, ApiError> {
    send(&st, Command::Pause).await
}

#[utoipa::path(post, path = "/api/resume", request_body = EmptyReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 422, description = "a field given (there are none)", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
async fn resume(
    State(st): State<AppState>,
    Body(EmptyReq {}): Body<EmptyReq>,
) -> Result<Json<Applied>, ApiError> {
    send(&st, Command::Resume).await
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct ResetReq {
    /// An embedded set's name, or a whole parameter set (full or overlay) as an object;
    /// absent: the current set.
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    params: Option<Value>,
}

#[utoipa::path(post, path = "/api/reset", request_body(content = ResetReq, description = "optional"), responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value, or a set the live loop cannot run (outside `GET /api/limits`' `params` bounds, or slower than real time in a 100 ms probe); `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
async fn reset(
    State(st): State<AppState>,
    Body(r): Body<ResetReq>,
) -> Result<Json<Applied>, ApiError> {
    let params = match r.params {
        None => ParamSet::clone(&st.live.snapshot.borrow().session.params),
        Some(Value::String(name)) => {
            ParamSet::named(&name).map_err(|e| ApiError::invalid("params", e.to_string()))?
        }
        Some(v @ Value::Object(_)) => ParamSet::from_json(&v.to_string()).map_err(|e| {
            let field = if e.path.is_empty() {
                "params".to_string()
            } else {
                format!("params.{}", e.path)
            };
            ApiError::invalid(&field, e.message)
        })?,
        Some(_) => {
            return Err(ApiError::invalid(
                "params",
                "a set name or a parameter-set object",
            ))
        }
    };
    bounds::check_params(&params)
        .map_err(|(path, message)| ApiError::invalid(&format!("params.{path}"), message))?;
    // Built and probed on a blocking thread, one reset at a time (each probe takes up to
    // 100 ms of a core), so that neither the loop nor the HTTP workers wait on it.
    static ONE_AT_A_TIME: tokio::sync::Semaphore = tokio::sync::Semaphore::const_new(1);
    let _permit = ONE_AT_A_TIME
        .acquire()
        .await
        .map_err(|_| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "shutting down", None))?;
    let prepared = tokio::task::spawn_blocking(move || {
        let prepared = Prepared::new(params)
            .map_err(|e| ApiError::invalid("params", e.to_string()))?;
        let factor = bounds::probe(prepared.sim());
        if factor < bounds::PROBE_MIN_FACTOR {
            return Err(ApiError::invalid(
                "params",
                format!(
                    "this set steps at {factor:.2} x real time on this machine (a {} ms probe); the live loop needs at least {}",
                    bounds::PROBE_BUDGET.as_millis(),
                    bounds::PROBE_MIN_FACTOR
                ),
            ));
        }
        Ok(prepared)
    })
    .await
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string(), None))??;
    send(&st, Command::Reset(Box::new(prepared))).await
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct RateReq {
    /// Simulated seconds per wall second in [0.01, 100], or "max".
    #[schema(value_type = Object)]
    rate: Value,
}

/// A command's answer.
#[derive(serde::Serialize, ToSchema)]
struct Applied {
    /// The simulation step at whose boundary the command applied.
    applied_at_step: u64,
    ok: bool,
}

/// Every error.
#[derive(serde::Serialize, ToSchema)]
struct ErrorBody {
    error: String,
    /// The offending input field, if there is one.
    field: Option<String>,
}

#[utoipa::path(put, path = "/api/rate", request_body = RateReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
async fn put_rate(
    State(st): State<AppState>,
    Body(r): Body<RateReq>,
) -> Result<Json<Applied>, ApiError> {
    let rate = parse_rate(&r.rate).map_err(|m| ApiError::invalid("rate", m))?;
    send(&st, Command::SetRate(rate)).await
}

/// A rate: a number in [`RATE_RANGE`] or "max".
pub fn parse_rate(v: &Value) -> Result<Rate, String> {
    match v {
        Value::String(s) if s == "max" => Ok(Rate::Max),
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if (RATE_RANGE.0..=RATE_RANGE.1).contains(&x) {
                Ok(Rate::Factor(x))
            } else {
                Err(format!(
                    "must be in [{}, {}] or \"max\"",
                    RATE_RANGE.0, RATE_RANGE.1
                ))
            }
        }
        _ => Err("a number or \"max\"".into()),
    }
}

/// A recording name: a plain file name stem, `[A-Za-z0-9_-]`, 1 to 64 characters.
pub fn check_recording_name(name: &str) -> Result<(), String> {
    let ok = (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(
            "must be 1-64 characters of A-Z, a-z, 0-9, _ and - (a plain file name, no extension)"
                .into(),
        )
    }
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct RecordingReq {
    /// Plain name; the file is `recordings/NAME.rrd`.
    name: String,
}

#[utoipa::path(post, path = "/api/recordings", request_body = RecordingReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody), (status = 409, description = "a recording is in progress, or the name is taken", body = ErrorBody), (status = 507, description = "the recordings folder is not writable or has too little free space", body = ErrorBody)))]
async fn start_recording(
    State(st): State<AppState>,
    Body(r): Body<RecordingReq>,
) -> Result<Json<Applied>, ApiError> {
    check_recording_name(&r.name).map_err(|m| ApiError::invalid("name", m))?;
    let path = st.recordings_dir.join(format!("{}.rrd", r.name));
    send(&st, Command::StartRecording { name: r.name, path }).await
}

#[utoipa::path(delete, path = "/api/recordings/current", request_body = EmptyReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 422, description = "a field given (there are none)", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody), (status = 409, description = "no recording in progress", body = ErrorBody)))]
async fn stop_recording(
    State(st): State<AppState>,
    Body(EmptyReq {}): Body<EmptyReq>,
) -> Result<Json<Applied>, ApiError> {
    send(&st, Command::StopRecording).await
}

/// One `.rrd` file in the recordings folder.
#[derive(serde::Serialize, ToSchema)]
struct RecordingEntry {
    name: String,
    bytes: u64,
    /// Whether it is the recording in progress.
    recording: bool,
    /// Why the server stopped it by itself (a full disk, a failed write), if it did since
    /// it started; the file's `stopped` property says so for good.
    #[serde(skip_serializing_if = "Option::is_none")]
    stopped: Option<String>,
}

#[derive(serde::Serialize, ToSchema)]
struct Recordings {
    /// By name.
    recordings: Vec<RecordingEntry>,
    /// The recording in progress, if any.
    current: Option<String>,
}

#[utoipa::path(get, path = "/api/recordings", responses((status = 200, description = "the recordings folder's `.rrd` files", body = Recordings)))]
async fn list_recordings(State(st): State<AppState>) -> Json<Recordings> {
    let current = st.live.snapshot.borrow().state.recording.clone();
    let stopped = st.live.stopped.lock().expect("not poisoned").clone();
    let mut list = Vec::new();
    if let Ok(dir) = std::fs::read_dir(&st.recordings_dir) {
        for e in dir.flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "rrd") {
                let name = p
                    .file_stem()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .to_string();
                let bytes = e.metadata().map(|m| m.len()).unwrap_or(0);
                let recording = current.as_deref() == Some(name.as_str());
                let stopped = stopped.get(&name).map(|s| s.reason.clone());
                list.push(RecordingEntry {
                    name,
                    bytes,
                    recording,
                    stopped,
                });
            }
        }
    }
    list.sort_by(|a, b| a.name.cmp(&b.name));
    Json(Recordings {
        recordings: list,
        current,
    })
}

#[utoipa::path(get, path = "/api/recordings/{name}", params(("name" = String, Path, description = "a recording name, optionally with `.rrd`")), responses((status = 200, description = "the .rrd file", content_type = "application/octet-stream"), (status = 404, description = "no such recording", body = ErrorBody), (status = 409, description = "still recording", body = ErrorBody), (status = 422, description = "not a recording name", body = ErrorBody)))]
async fn get_recording(
    State(st): State<AppState>,
    axum::extract::Path(name): axum::extract::Path<String>,
) -> Result<Response, ApiError> {
    let name = name.strip_suffix(".rrd").unwrap_or(&name).to_string();
    check_recording_name(&name).map_err(|m| ApiError::invalid("name", m))?;
    if st.live.snapshot.borrow().state.recording.as_deref() == Some(name.as_str()) {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "still recording: stop it first",
            Some("name"),
        ));
    }
    let path = st.recordings_dir.join(format!("{name}.rrd"));
    download(&path, &name).await
}

/// Bytes a download reads from its file at a time.
const DOWNLOAD_CHUNK_BYTES: usize = 64 * 1024;

/// The recording at `path` as an attachment, streamed from disk a chunk at a time: a
/// download holds one chunk in memory, not the file (twenty parallel downloads of a 50 MB
/// recording once took a GB).
async fn download(path: &std::path::Path, name: &str) -> Result<Response, ApiError> {
    let not_found = || {
        ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no recording named `{name}`"),
            Some("name"),
        )
    };
    let file = tokio::fs::File::open(path).await.map_err(|_| not_found())?;
    let meta = file.metadata().await.map_err(|_| not_found())?;
    if !meta.is_file() {
        return Err(not_found());
    }
    // The file as long as it is now: the body matches its Content-Length.
    let file = tokio::io::AsyncReadExt::take(file, meta.len());
    let body = axum::body::Body::from_stream(tokio_util::io::ReaderStream::with_capacity(
        file,
        DOWNLOAD_CHUNK_BYTES,
    ));
    Ok((
        [
            (
                axum::http::header::CONTENT_TYPE,
                "application/octet-stream".to_string(),
            ),
            (
                axum::http::header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{name}.rrd\""),
            ),
            (axum::http::header::CONTENT_LENGTH, meta.len().to_string()),
        ],
        body,
    )
        .into_response())
}

#[utoipa::path(get, path = "/api/state", responses((status = 200, description = "the latest state: time, Psi, rate, pause, recording, status, the support, each leg and the stick figure", body = crate::serve::live::State)))]
async fn state(State(st): State<AppState>) -> Response {
    let json = st.live.snapshot.borrow().state_json.clone();
    (
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        json.to_string(),
    )
        .into_response()
}

#[utoipa::path(get, path = "/api/metrics", responses((status = 200, description = "gait figures after 2 s, and the last steps of each leg", body = crate::serve::live::Metrics)))]
async fn metrics(State(st): State<AppState>) -> Json<crate::serve::live::Metrics> {
    Json(st.live.snapshot.borrow().metrics.clone())
}

#[utoipa::path(get, path = "/api/params", responses((status = 200, description = "the running parameter set, in the parameter file's format (sim/params/README.md)", body = Object)))]
async fn params(State(st): State<AppState>) -> Json<ParamSet> {
    Json(ParamSet::clone(&st.live.snapshot.borrow().session.params))
}

#[utoipa::path(get, path = "/api/session", responses((status = 200, description = "the session since the start or the last reset as an experiment file (sim/experiments/README.md): the parameter set, the Psi it began with, and every input (Psi, first step, push) at the step it applied, as `t_s` = step x dt; `felis run --experiment` of it steps through the same states and gives the same gait figures as `GET /api/metrics` at the same step", body = Object), (status = 409, description = "not replayable: nothing has run yet, longer than an experiment may last, or too many inputs", body = ErrorBody)))]
async fn session(State(st): State<AppState>) -> Result<Json<Value>, ApiError> {
    let snap = st.live.snapshot.borrow().clone();
    let e = snap
        .session
        .experiment(snap.state.step)
        .map_err(|e| ApiError::new(StatusCode::CONFLICT, e, None))?;
    Ok(Json(e.to_json()))
}

/// Snapshots are streamed at this rate at most.
const STREAM_HZ: u64 = 30;

/// Server-Sent Events: `snapshot` (the state, at most 30 Hz) and `event` (every gait or
/// fall event). A slow client skips snapshots (only the latest is kept) and, past the
/// broadcast buffer, events; it never holds up the simulation. The stream ends when the
/// simulation loop stops (server shutdown).
#[utoipa::path(get, path = "/api/stream", responses((status = 200, description = "`snapshot` events (the state, as `GET /api/state`, <= 30 Hz) and `event` events (touch_down, lift_off, phase, push, fall)", content_type = "text/event-stream"), (status = 401, description = "a token is configured and this request lacks it (header or `access_token`)", body = ErrorBody)))]
async fn stream(
    State(st): State<AppState>,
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
    let events = BroadcastStream::new(st.live.events.subscribe()).filter_map(|e| {
        // Lagged: skip what was missed.
        e.ok().map(|e| {
            Ok(SseEvent::default()
                .event("event")
                .data(serde_json::to_string(&e).expect("serialises")))
        })
    });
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
struct Info {
    /// The live Rerun stream's gRPC address (null if off).
    rerun_url: Option<String>,
    /// Felis streams into a viewer that already listened there instead of serving it.
    rerun_into_viewer: bool,
    /// The Rerun web viewer the server hosts, opened on the stream (null if none).
    viewer_url: Option<String>,
    /// Whether mutating requests and the stream need a bearer token.
    token_required: bool,
}

#[utoipa::path(get, path = "/api/info", responses((status = 200, body = Info)))]
async fn info(State(st): State<AppState>) -> Json<Info> {
    Json(Info {
        rerun_url: st.rerun_url.clone(),
        rerun_into_viewer: st.rerun_into_viewer,
        viewer_url: st.viewer_url.clone(),
        token_required: st.access.token.is_some(),
    })
}

#[derive(serde::Serialize, ToSchema)]
struct Health {
    ok: bool,
    /// `stepping`, `idle` (paused or fallen), `stuck` (no progress for longer than 2 s
    /// while it should step) or `stopped` (the loop has ended).
    #[schema(value_type = String)]
    simulation: &'static str,
    /// Wall time since the loop last made progress (s).
    since_progress_s: f64,
}

/// The loop as the probes see it.
fn health(st: &AppState) -> (LoopHealth, Health) {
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

fn probe_answer(ok: bool, body: Health) -> (StatusCode, Json<Health>) {
    let status = if ok {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(Health { ok, ..body }))
}

#[utoipa::path(get, path = "/healthz", responses((status = 200, description = "serving, and the simulation loop alive (stepping, or paused or fallen)", body = Health), (status = 503, description = "the loop has made no progress for longer than 2 s while it should step, or has stopped", body = Health)))]
async fn healthz(State(st): State<AppState>) -> (StatusCode, Json<Health>) {
    let (h, body) = health(&st);
    probe_answer(h != LoopHealth::Stuck, body)
}

#[utoipa::path(get, path = "/readyz", responses((status = 200, description = "serving and stepping", body = Health), (status = 503, description = "not stepping: paused, fallen, stuck or stopped", body = Health)))]
async fn readyz(State(st): State<AppState>) -> (StatusCode, Json<Health>) {
    let (h, body) = health(&st);
    probe_answer(h == LoopHealth::Stepping, body)
}

#[utoipa::path(get, path = "/api/openapi.json", responses((status = 200, description = "this document (OpenAPI 3.1)", body = Object)))]
async fn openapi_json() -> Json<Value> {
    Json(openapi().clone())
}

async fn not_found() -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "no such route", None)
}

/// Every route with its OpenAPI operation: the document is made from this, so it lists
/// exactly the routes the server has.
fn routes() -> OpenApiRouter<AppState> {
    use utoipa_axum::routes;
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(healthz))
        .routes(routes!(readyz))
        .routes(routes!(state))
        .routes(routes!(metrics))
        .routes(routes!(params))
        .routes(routes!(session))
        .routes(routes!(get_psi, put_psi))
        .routes(routes!(first_step))
        .routes(routes!(perturb))
        .routes(routes!(pause))
        .routes(routes!(resume))
        .routes(routes!(reset))
        .routes(routes!(put_rate))
        .routes(routes!(stream))
        .routes(routes!(start_recording, list_recordings))
        .routes(routes!(stop_recording))
        .routes(routes!(get_recording))
        .routes(routes!(limits))
        .routes(routes!(info))
        .routes(routes!(openapi_json))
}

pub fn router(st: AppState) -> Router {
    let (api, _) = routes().split_for_parts();
    api
        // The dashboard: `/` and its files under `/web/`; any other route is a JSON 404.
        .merge(crate::serve::web::routes())
        .route_layer(axum::middleware::from_fn(crate::serve::guard::require_json))
        .fallback(not_found)
        .method_not_allowed_fallback(|| async {
            ApiError::new(
                StatusCode::METHOD_NOT_ALLOWED,
                "method not allowed on this route",
                None,
            )
        })
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .layer(axum::middleware::from_fn_with_state(
            st.clone(),
            crate::serve::guard::guard,
        ))
        // Outermost, so that it sees every answer, the guard's refusals too.
        .layer(axum::middleware::from_fn_with_state(
            st.clone(),
            log_request,
        ))
        .with_state(st)
}

/// `--access-log`: method, path (never the query, which may hold a token), status and
/// latency of each request, one line on stderr.
async fn log_request(
    State(st): State<AppState>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    if !st.access_log {
        return next.run(req).await;
    }
    let (method, path) = (req.method().clone(), req.uri().path().to_string());
    let start = std::time::Instant::now();
    let res = next.run(req).await;
    eprintln!(
        "felis: {method} {path} {} {:.1} ms",
        res.status().as_u16(),
        1e3 * start.elapsed().as_secs_f64()
    );
    res
}

#[utoipa::path(get, path = "/api/limits", responses((status = 200, description = "every numeric input bound", body = Limits)))]
async fn limits() -> Json<Limits> {
    Json(live_limits())
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "Felis",
        description = "Live neuromechanical cat-locomotion experiments: the Maufroy et al. (2008) leg controller on a rapier2d hind-leg rig."
    ),
    components(schemas(
        PsiReq,
        LegReq,
        PerturbReq,
        ResetReq,
        RateReq,
        RecordingReq,
        EmptyReq,
        Applied,
        ErrorBody
    ))
)]
struct ApiDoc;

/// The OpenAPI document: paths and responses from the handlers' annotations; the request
/// bodies' schemas from [`request_schemas`], which state every bound exactly.
pub fn openapi() -> &'static Value {
    static DOC: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    DOC.get_or_init(|| {
        let (_, api) = routes().split_for_parts();
        let mut doc = serde_json::to_value(api).expect("serialises");
        for (name, schema) in request_schemas() {
            doc["components"]["schemas"][name] = schema;
        }
        // The download's name: a recording name, with or without its extension.
        doc["paths"]["/api/recordings/{name}"]["get"]["parameters"][0]["schema"]["pattern"] =
            json!(RECORDING_NAME_PATTERN.replace('$', r"(\.rrd)?$"));
        // Reset takes an empty body (the current set).
        doc["paths"]["/api/reset"]["post"]["requestBody"]["required"] = json!(false);
        // The access rules (`guard`), which answer before any route.
        let error = |description: &str| {
            json!({"description": description, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}})
        };
        for ops in doc["paths"].as_object_mut().expect("paths").values_mut() {
            for (method, op) in ops.as_object_mut().expect("operations") {
                let responses = &mut op["responses"];
                if method == "get" || method == "head" {
                    responses["403"] = error("the Host header is not this server's (a loopback name, the bound address, or one given with --allow-host): DNS rebinding");
                } else {
                    responses["403"] = error("the Host header is not this server's (a loopback name, the bound address, or --allow-host), or the Origin header is another site's (not this server nor --allow-origin)");
                    responses["415"] = error("not `Content-Type: application/json` (required of every request that changes state, bodyless too)");
                }
            }
        }
        doc
    })
}

/// JSON Schemas of the request bodies, from the same constants the server checks against,
/// so that a body is valid by the schema exactly when the server accepts it (but for a
/// parameter-set object in `reset`, whose hundreds of values the server validates).
pub fn request_schemas() -> Vec<(&'static str, Value)> {
    let strict = |props: Value, required: &[&str]| json!({"type": "object", "properties": props, "required": required, "additionalProperties": false});
    let vector = |max: f64, unit: &str| {
        json!({"type": "array", "items": {"type": "number", "minimum": -max, "maximum": max},
               "minItems": 2, "maxItems": 2, "description": format!("[x forward, y up] ({unit}), each component within ±{max}")})
    };
    let body = json!({"type": "string", "enum": felis_sim::sim::BODY_NAMES});
    let embedded: Vec<&str> = felis_sim::params::EMBEDDED
        .iter()
        .map(|(n, _)| *n)
        .collect();
    vec![
        (
            "PsiReq",
            strict(
                json!({
                    "psi": {"type": "number", "minimum": PSI_RANGE.start(), "maximum": PSI_RANGE.end(), "description": "descending drive"},
                    "ramp_s": {"type": "number", "minimum": 0.0, "maximum": bounds::RAMP_S_MAX, "description": "ramp time (s); 0 or absent: at once"},
                }),
                &["psi"],
            ),
        ),
        (
            "LegReq",
            strict(
                json!({"leg": {"type": "string", "enum": ["left", "right"]}}),
                &["leg"],
            ),
        ),
        (
            "PerturbReq",
            json!({"oneOf": [
                strict(json!({"body": body, "impulse": vector(limits::MAX_IMPULSE, "N s")}), &["body", "impulse"]),
                strict(json!({"body": body, "force": vector(limits::MAX_FORCE, "N"),
                    "duration_s": {"type": "number", "minimum": bounds::FORCE_DURATION_S_MIN, "maximum": limits::MAX_FORCE_DURATION}}),
                    &["body", "force", "duration_s"]),
            ]}),
        ),
        (
            "ResetReq",
            strict(
                json!({"params": {
                    "description": "an embedded set's name, or a parameter set (full, or an overlay naming its base) as an object; null or absent: the current set",
                    "oneOf": [{"type": "string", "enum": embedded}, {"type": "object"}, {"type": "null"}],
                }}),
                &[],
            ),
        ),
        (
            "RateReq",
            strict(
                json!({"rate": {
                    "description": "simulated seconds per wall second, or \"max\"",
                    "oneOf": [{"type": "number", "minimum": RATE_RANGE.0, "maximum": RATE_RANGE.1}, {"type": "string", "enum": ["max"]}],
                }}),
                &["rate"],
            ),
        ),
        ("EmptyReq", strict(json!({}), &[])),
        (
            "RecordingReq",
            strict(
                json!({"name": {"type": "string", "pattern": RECORDING_NAME_PATTERN,
            "description": "plain name; the file is recordings/NAME.rrd"}}),
                &["name"],
            ),
        ),
    ]
}

/// What [`check_recording_name`] accepts, as a regular expression.
pub const RECORDING_NAME_PATTERN: &str = "^[A-Za-z0-9_-]{1,64}$";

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
        rate: [RATE_RANGE.0, RATE_RANGE.1],
        body_bytes_max: MAX_BODY_BYTES,
        connections_max: conn::connection_limit(),
        head_timeout_s: conn::HEAD_TIMEOUT.as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio_stream::StreamExt;

    /// A download streams from disk: the body of a 64 MB file comes in chunks of at most
    /// [`DOWNLOAD_CHUNK_BYTES`], in order and whole, with its length announced; a missing
    /// file or a folder is a 404.
    #[tokio::test]
    async fn a_download_streams_the_file_a_chunk_at_a_time() {
        let dir = std::env::temp_dir().join(format!("felis-download-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("big.rrd");
        let len: u64 = 64 << 20;
        let marks: Vec<u64> = (0..7).map(|k| k * (10 << 20) + 12_345).collect();
        {
            use std::io::{Seek, Write};
            let mut f = std::fs::File::create(&path).unwrap();
            // Sparse: no disk space but the marks' blocks.
            f.set_len(len).unwrap();
            for (k, &at) in marks.iter().enumerate() {
                f.seek(std::io::SeekFrom::Start(at)).unwrap();
                f.write_all(&[k as u8 + 1]).unwrap();
            }
        }
        let resp = download(&path, "big").await.unwrap();
        assert_eq!(resp.status(), StatusCode::OK);
        assert_eq!(
            resp.headers()[axum::http::header::CONTENT_LENGTH],
            len.to_string()
        );
        let mut body = resp.into_body().into_data_stream();
        let (mut at, mut largest, mut seen) = (0u64, 0usize, Vec::new());
        while let Some(chunk) = body.next().await {
            let chunk = chunk.unwrap();
            for (i, &b) in chunk.iter().enumerate().filter(|(_, &b)| b != 0) {
                seen.push((at + i as u64, b));
            }
            at += chunk.len() as u64;
            largest = largest.max(chunk.len());
        }
        assert_eq!(at, len);
        assert!(
            largest <= DOWNLOAD_CHUNK_BYTES,
            "a chunk of {largest} bytes: the file was read whole"
        );
        let want: Vec<(u64, u8)> = marks
            .iter()
            .enumerate()
            .map(|(k, &m)| (m, k as u8 + 1))
            .collect();
        assert_eq!(seen, want);
        for missing in [dir.join("none.rrd"), dir.clone()] {
            let e = download(&missing, "none").await.unwrap_err();
            assert_eq!(e.status, StatusCode::NOT_FOUND);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
