//! Who may use the API, checked for every request in this order (1-3 in one layer before
//! any route, 4 on the routes):
//!
//! 1. **Host** (403, field `Host`): the Host header names this server: a loopback name
//!    (`localhost`, `127.0.0.1` or any 127/8 address, `[::1]`, any port), the address it is
//!    bound to (any IP address when bound to all interfaces), or a name given with
//!    `--allow-host` (`*`: any). A page of `evil.example` whose name is rebound to
//!    127.0.0.1 (DNS rebinding) sends `Host: evil.example` and is refused.
//! 2. **Origin** (403, field `Origin`), for requests that change state (POST, PUT, PATCH,
//!    DELETE; other methods only read or have no route): an `Origin` header, if present, is this server itself (scheme
//!    `http` or `https`, the Host header's name and port) or one given with
//!    `--allow-origin` (`*`: any). Browsers send it on every cross-site POST.
//! 3. **Token** (401, field `Authorization`): with `--token`, mutating requests and the
//!    stream need `Authorization: Bearer` (the stream may carry `?access_token=`).
//! 4. **Content-Type** (415, field `Content-Type`), for requests that change state, bodyless
//!    too: `application/json`. A cross-site form or a "simple" fetch can only send
//!    `text/plain`, form types or none without a CORS preflight, which this server never
//!    grants.
//!
//! As Jupyter does: together, no other web page can drive or read a server that has no
//! token.

use crate::serve::api::{ApiError, AppState};
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, Method, StatusCode};
use axum::response::{IntoResponse, Response};
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;

/// The access rules' settings.
#[derive(Debug, Clone)]
pub struct Access {
    /// With a token, every mutating request and the stream need `Authorization: Bearer`.
    pub token: Option<Arc<str>>,
    /// Host names allowed besides the loopback names and the bound address (lower case).
    pub allow_hosts: Vec<String>,
    /// Origins allowed besides the server's own (`scheme://host[:port]`, lower case).
    pub allow_origins: Vec<String>,
    /// The address the server listens on.
    pub bound: SocketAddr,
}

impl Access {
    pub fn new(
        token: Option<Arc<str>>,
        allow_hosts: &[String],
        allow_origins: &[String],
        bound: SocketAddr,
    ) -> Self {
        Access {
            token,
            allow_hosts: allow_hosts.iter().map(|h| h.to_ascii_lowercase()).collect(),
            allow_origins: allow_origins
                .iter()
                .map(|o| o.trim_end_matches('/').to_ascii_lowercase())
                .collect(),
            bound,
        }
    }

    /// Whether a Host header value names this server.
    pub fn host_allowed(&self, host: &str) -> bool {
        let Some((name, _)) = split_host(host) else {
            return false;
        };
        if name == "localhost" || self.allow_hosts.iter().any(|h| h == "*" || *h == name) {
            return true;
        }
        match name
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<IpAddr>()
        {
            Ok(ip) => {
                ip.is_loopback()
                    || ip == self.bound.ip()
                    // Bound to all interfaces: any address of this machine. No name can be
                    // rebound to an address literal.
                    || self.bound.ip().is_unspecified()
            }
            Err(_) => false,
        }
    }

    /// Whether an Origin header value is this server (as the Host header names it) or
    /// allowed.
    pub fn origin_allowed(&self, origin: &str, host: &str) -> bool {
        let origin = origin.trim_end_matches('/').to_ascii_lowercase();
        if self.allow_origins.iter().any(|o| o == "*" || *o == origin) {
            return true;
        }
        let Some((scheme, authority)) = origin.split_once("://") else {
            return false; // "null" (a sandboxed frame, a file) and anything malformed
        };
        let default_port = match scheme {
            "http" => 80,
            "https" => 443,
            _ => return false,
        };
        let (Some((o_name, o_port)), Some((h_name, h_port))) =
            (split_host(authority), split_host(host))
        else {
            return false;
        };
        o_name == h_name && o_port.unwrap_or(default_port) == h_port.unwrap_or(default_port)
    }
}

/// A Host header value's name (lower case; an IPv6 address keeps its brackets) and port.
fn split_host(host: &str) -> Option<(String, Option<u16>)> {
    let host = host.trim().to_ascii_lowercase();
    let (name, port) = if host.starts_with('[') {
        let end = host.find(']')?;
        let (name, rest) = host.split_at(end + 1);
        match rest {
            "" => (name, None),
            r => (name, Some(r.strip_prefix(':')?)),
        }
    } else {
        match host.split_once(':') {
            None => (host.as_str(), None),
            Some((n, p)) => (n, Some(p)),
        }
    };
    let port = match port {
        None => None,
        Some(p) => Some(p.parse::<u16>().ok()?),
    };
    let ok = !name.is_empty()
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-._[]:".contains(&b));
    ok.then(|| (name.to_string(), port))
}

/// The request's Host: the header (HTTP/1.1), or the URI's authority (HTTP/2).
fn host_of(req: &Request) -> Option<String> {
    match req.headers().get(header::HOST) {
        Some(h) => h.to_str().ok().map(str::to_string),
        None => req.uri().authority().map(|a| a.to_string()),
    }
}

/// The methods the API changes state with; any other is a read or has no route (405).
fn changes_state(m: &Method) -> bool {
    matches!(
        *m,
        Method::POST | Method::PUT | Method::PATCH | Method::DELETE
    )
}

/// `application/json`, with parameters (`; charset=utf-8`) or not.
fn is_json(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|t| t.trim().eq_ignore_ascii_case("application/json"))
}

/// Rules 1 to 3, before any route: see the module's documentation.
pub async fn guard(
    State(st): State<AppState>,
    req: Request,
    next: axum::middleware::Next,
) -> Response {
    let access = &st.access;
    let Some(host) = host_of(&req).filter(|h| access.host_allowed(h)) else {
        return ApiError::new(
            StatusCode::FORBIDDEN,
            "this Host is not this server's (a loopback name, the bound address, or one given with --allow-host)",
            Some("Host"),
        )
        .into_response();
    };
    let mutating = changes_state(req.method());
    if mutating {
        if let Some(origin) = req.headers().get(header::ORIGIN) {
            let ok = origin
                .to_str()
                .is_ok_and(|o| access.origin_allowed(o, &host));
            if !ok {
                return ApiError::new(
                    StatusCode::FORBIDDEN,
                    "cross-origin request refused (the Origin is not this server nor one given with --allow-origin)",
                    Some("Origin"),
                )
                .into_response();
            }
        }
    }
    if let Some(token) = &access.token {
        let guarded = req.method() != Method::GET || req.uri().path() == "/api/stream";
        if guarded && !token_given(&req, token) {
            let mut r = ApiError::new(
                StatusCode::UNAUTHORIZED,
                "this server needs `Authorization: Bearer <token>` for this request",
                Some("Authorization"),
            )
            .into_response();
            r.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                axum::http::HeaderValue::from_static("Bearer"),
            );
            return r;
        }
    }
    next.run(req).await
}

/// Rule 4, on the routes only (a layer of each route: a method a route does not have
/// still gets 405, an unknown route 404).
pub async fn require_json(req: Request, next: axum::middleware::Next) -> Response {
    if changes_state(req.method()) && !is_json(req.headers()) {
        return ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "a request that changes state needs `Content-Type: application/json` (with or without a body)",
            Some("Content-Type"),
        )
        .into_response();
    }
    next.run(req).await
}

/// The bearer token, from the header or (the stream only, since a browser's EventSource
/// cannot set headers) `?access_token=`.
fn token_given(req: &Request, token: &str) -> bool {
    let header = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    // As a browser sends it: percent-encoded (the dashboard's encodeURIComponent turns
    // `+`, `/` and `=` into %2B, %2F, %3D).
    let query = req
        .uri()
        .query()
        .and_then(|q| q.split('&').find_map(|kv| kv.strip_prefix("access_token=")))
        .and_then(percent_decode);
    let given = header
        .map(str::to_string)
        .or(if req.uri().path() == "/api/stream" {
            query
        } else {
            None
        });
    given.is_some_and(|g| token_matches(&g, token))
}

/// `%XX` escapes decoded (a `+` stays a `+`: tokens have no spaces); None for a broken
/// escape or bytes that are not UTF-8.
fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// Constant time in the token's content (its length may show).
pub fn token_matches(given: &str, token: &str) -> bool {
    use subtle::ConstantTimeEq;
    given.len() == token.len() && bool::from(given.as_bytes().ct_eq(token.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn access(bind: &str, hosts: &[&str], origins: &[&str]) -> Access {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        Access::new(None, &s(hosts), &s(origins), bind.parse().unwrap())
    }

    #[test]
    fn hosts() {
        let a = access("127.0.0.1:8080", &["lab-pc"], &[]);
        for ok in [
            "localhost",
            "LocalHost:8080",
            "127.0.0.1:1",
            "127.1.2.3",
            "[::1]:8080",
            "[::1]",
            "lab-pc:80",
        ] {
            assert!(a.host_allowed(ok), "{ok}");
        }
        for no in [
            "evil.example",
            "evil.example:8080",
            "localhost.evil.example",
            "127.0.0.1.nip.io",
            "10.0.0.1:8080",
            "",
            "localhost:99999",
            "localhost:80:80",
            "[::1]x",
            "a b",
        ] {
            assert!(!a.host_allowed(no), "{no}");
        }
        // Bound to all interfaces: any address literal, still no foreign name.
        let a = access("0.0.0.0:8080", &[], &[]);
        assert!(a.host_allowed("192.168.1.7:8080"));
        assert!(!a.host_allowed("evil.example:8080"));
        assert!(access("10.1.1.1:80", &[], &[]).host_allowed("10.1.1.1"));
        assert!(access("127.0.0.1:80", &["*"], &[]).host_allowed("any.example"));
    }

    #[test]
    fn origins() {
        let a = access("127.0.0.1:8080", &[], &["http://dash.example:3000/"]);
        let h = "127.0.0.1:8080";
        assert!(a.origin_allowed("http://127.0.0.1:8080", h));
        assert!(a.origin_allowed("HTTP://127.0.0.1:8080/", h));
        assert!(a.origin_allowed("http://dash.example:3000", h));
        assert!(a.origin_allowed("http://localhost", "localhost"));
        assert!(a.origin_allowed("http://localhost:80", "localhost"));
        assert!(a.origin_allowed("https://felis.lab", "felis.lab"));
        for no in [
            "http://127.0.0.1:8081",
            "http://localhost:8080",
            "http://evil.example",
            "null",
            "file://",
            "ws://127.0.0.1:8080",
            "http://dash.example:3001",
        ] {
            assert!(!a.origin_allowed(no, h), "{no}");
        }
    }

    #[test]
    fn query_tokens_are_percent_decoded() {
        assert_eq!(
            percent_decode("a%2Bb%2Fc%3D%3D").as_deref(),
            Some("a+b/c==")
        );
        assert_eq!(
            percent_decode("plain+token").as_deref(),
            Some("plain+token")
        );
        assert_eq!(percent_decode("bad%2"), None);
        assert_eq!(percent_decode("bad%zz"), None);
        assert_eq!(percent_decode("%FF"), None, "not UTF-8");
        let token = "s3cret+with/slash=";
        let req = |q: &str| {
            Request::builder()
                .uri(format!("/api/stream?x=1&access_token={q}"))
                .body(axum::body::Body::empty())
                .unwrap()
        };
        assert!(token_given(&req("s3cret%2Bwith%2Fslash%3D"), token));
        assert!(token_given(&req("s3cret+with/slash="), token));
        assert!(!token_given(&req("s3cret%2Bwith%2Fslash"), token));
        // Only the stream takes a query token.
        let other = Request::builder()
            .uri("/api/state?access_token=s3cret%2Bwith%2Fslash%3D")
            .body(axum::body::Body::empty())
            .unwrap();
        assert!(!token_given(&other, token));
    }

    #[test]
    fn json_content_types() {
        let h = |v: &str| {
            let mut m = HeaderMap::new();
            m.insert(header::CONTENT_TYPE, v.parse().unwrap());
            m
        };
        assert!(is_json(&h("application/json")));
        assert!(is_json(&h("Application/JSON; charset=utf-8")));
        assert!(!is_json(&h("text/plain")));
        assert!(!is_json(&h("application/jsonx")));
        assert!(!is_json(&HeaderMap::new()));
    }
}
