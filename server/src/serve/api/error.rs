//! The API's errors (`{"error", "field"}` with a 4xx) and its strict JSON body extractor.

use super::*;

/// An API error: status, message, and the offending field if there is one.
#[derive(Debug)]
pub struct ApiError {
    pub(super) status: StatusCode,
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
    pub(super) fn invalid(field: &str, error: impl Into<String>) -> Self {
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
            let syntax = inner.is_syntax() || inner.is_eof();
            // Malformed JSON breaks before any field is known ("?"): it names the body as
            // a whole ("$", JSONPath's root), and its message where it broke (line and
            // column).
            let field = Some(felis_sim::params::field_path(&path, &inner.to_string()))
                .filter(|f| !f.is_empty() && f != "?")
                .or_else(|| syntax.then(|| "$".to_string()));
            let status = if syntax {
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

pub(super) fn finite(field: &str, v: f64) -> Result<f64, ApiError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ApiError::invalid(field, "must be a finite number"))
    }
}

/// Every error.
#[derive(serde::Serialize, ToSchema)]
pub(super) struct ErrorBody {
    error: String,
    /// The offending input field, if there is one.
    field: Option<String>,
}
