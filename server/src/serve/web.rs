//! The browser dashboard (`web/`), embedded in the binary so that `felis serve` serves it
//! from any working directory and nothing is fetched from elsewhere at run time.

use axum::http::header;
use axum::routing::get;
use axum::Router;

/// URL path, content type, bytes.
const FILES: &[(&str, &str, &[u8])] = &[
    (
        "/",
        "text/html; charset=utf-8",
        include_bytes!("../../../web/index.html"),
    ),
    (
        "/web/app.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/app.js"),
    ),
    (
        "/web/style.css",
        "text/css; charset=utf-8",
        include_bytes!("../../../web/style.css"),
    ),
    (
        "/web/vendor/uplot/uPlot.iife.min.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/vendor/uplot/uPlot.iife.min.js"),
    ),
    (
        "/web/vendor/uplot/uPlot.min.css",
        "text/css; charset=utf-8",
        include_bytes!("../../../web/vendor/uplot/uPlot.min.css"),
    ),
    (
        "/web/vendor/uplot/LICENSE",
        "text/plain; charset=utf-8",
        include_bytes!("../../../web/vendor/uplot/LICENSE"),
    ),
];

/// The dashboard's routes. `no-cache`: after an upgrade of the server a reload gets the new
/// page rather than a stale script talking to a changed API.
pub fn routes<S: Clone + Send + Sync + 'static>() -> Router<S> {
    FILES.iter().fold(Router::new(), |r, &(path, ty, body)| {
        r.route(
            path,
            get(move || async move {
                (
                    [
                        (header::CONTENT_TYPE, ty),
                        (header::CACHE_CONTROL, "no-cache"),
                    ],
                    body,
                )
            }),
        )
    })
}
