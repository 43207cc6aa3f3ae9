//! The routes of the server's recordings: start, stop, list, download.

use super::*;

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
pub(super) struct RecordingReq {
    /// Plain name; the file is `recordings/NAME.rrd`.
    name: String,
}

#[utoipa::path(post, path = "/api/recordings", operation_id = "startRecording", summary = "Start a recording to an .rrd file", security((), ("bearer" = [])), request_body = RecordingReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody), (status = 409, description = "a recording is in progress, or the name is taken", body = ErrorBody), (status = 507, description = "the recordings folder is not writable or has too little free space", body = ErrorBody)))]
pub(super) async fn start_recording(
    State(st): State<AppState>,
    Body(r): Body<RecordingReq>,
) -> Result<Json<Applied>, ApiError> {
    check_recording_name(&r.name).map_err(|m| ApiError::invalid("name", m))?;
    let path = st.recordings_dir.join(format!("{}.rrd", r.name));
    send(&st, Command::StartRecording { name: r.name, path }).await
}

#[utoipa::path(delete, path = "/api/recordings/current", operation_id = "stopRecording", summary = "Stop the current recording", security((), ("bearer" = [])), request_body = EmptyReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 422, description = "a field given (there are none)", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody), (status = 409, description = "no recording in progress", body = ErrorBody)))]
pub(super) async fn stop_recording(
    State(st): State<AppState>,
    Body(EmptyReq {}): Body<EmptyReq>,
) -> Result<Json<Applied>, ApiError> {
    send(&st, Command::StopRecording).await
}

/// One `.rrd` file in the recordings folder.
#[derive(serde::Serialize, ToSchema)]
pub(super) struct RecordingEntry {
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
pub(super) struct Recordings {
    /// By name.
    recordings: Vec<RecordingEntry>,
    /// The recording in progress, if any.
    current: Option<String>,
}

#[utoipa::path(get, path = "/api/recordings", operation_id = "listRecordings", summary = "List the recordings", responses((status = 200, description = "the recordings folder's `.rrd` files", body = Recordings)))]
pub(super) async fn list_recordings(State(st): State<AppState>) -> Json<Recordings> {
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

#[utoipa::path(get, path = "/api/recordings/{name}", operation_id = "downloadRecording", summary = "Download a recording", params(("name" = String, Path, description = "a recording name, optionally with `.rrd`")), responses((status = 200, description = "the .rrd file", content_type = "application/octet-stream"), (status = 404, description = "no such recording", body = ErrorBody), (status = 409, description = "still recording", body = ErrorBody), (status = 422, description = "not a recording name", body = ErrorBody)))]
pub(super) async fn get_recording(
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
pub(super) const DOWNLOAD_CHUNK_BYTES: usize = 64 * 1024;

/// The recording at `path` as an attachment, streamed from disk a chunk at a time: a
/// download holds one chunk in memory, not the file (twenty parallel downloads of a 50 MB
/// recording once took a GB).
pub(super) async fn download(path: &std::path::Path, name: &str) -> Result<Response, ApiError> {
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

/// What [`check_recording_name`] accepts, as a regular expression.
pub const RECORDING_NAME_PATTERN: &str = "^[A-Za-z0-9_-]{1,64}$";
