//! The HTTP/JSON API. Handlers stay thin: parse and validate, send a command to the
//! simulation thread, answer. Every error is `{"error": "...", "field": "..."}` with a 4xx
//! status (5xx only if the simulation thread is gone).

use crate::catalog;
use crate::serve::guard::Access;
use crate::serve::live::{
    Chosen, Command, CommandError, Live, LoopHealth, Prepared, Rate, RATE_RANGE,
};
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

mod control;
mod docs;
mod error;
mod reading;
mod recordings;

pub use control::parse_rate;
use control::*;
pub use docs::openapi;
use docs::*;
pub use error::*;
use reading::*;
use recordings::*;
pub use recordings::{check_recording_name, RECORDING_NAME_PATTERN};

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

#[utoipa::path(get, path = "/api/openapi.json", operation_id = "getOpenApi", summary = "Read this OpenAPI document", responses((status = 200, description = "this document (OpenAPI 3.1)", body = Object)))]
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
        .routes(routes!(sets))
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
