//! The OpenAPI document: paths from the handlers' annotations, request schemas from the
//! server's own bounds.

use super::*;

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
    )),
    modifiers(&BearerToken)
)]
pub(super) struct ApiDoc;

/// The token scheme of `--token`: the operations that change state, and the stream, list
/// it beside an empty alternative, since a server started without a token needs none.
struct BearerToken;

impl utoipa::Modify for BearerToken {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let scheme = HttpBuilder::new()
            .scheme(HttpAuthScheme::Bearer)
            .description(Some(
                "`Authorization: Bearer <token>`, needed when the server runs with --token (GET /api/info says whether it does); the stream also takes `?token=`",
            ))
            .build();
        doc.components
            .get_or_insert_with(Default::default)
            .add_security_scheme("bearer", SecurityScheme::Http(scheme));
    }
}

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

/// What an override of `set` looks like: a path, `=`, and a decimal number, with the
/// white space around either that `--set` trims (Rust's, spelt out: JSON Schema's `\s`
/// is not quite it). Whether the path names a parameter is the set's to say.
pub const SET_PATTERN: &str = concat!(
    r"^[^=]+=[\t\n\u000b\f\r \u0085\u00a0\u1680\u2000-\u200a\u2028\u2029\u202f\u205f\u3000]*",
    r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?",
    r"[\t\n\u000b\f\r \u0085\u00a0\u1680\u2000-\u200a\u2028\u2029\u202f\u205f\u3000]*$"
);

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
                    "description": "an embedded set's name (`GET /api/sets`), or a parameter set (full, or an overlay naming its base) as an object; null or absent: the current set",
                    "oneOf": [{"type": "string", "enum": embedded}, {"type": "object"}, {"type": "null"}],
                }, "set": {
                    "description": "PATH=VALUE overrides of that set, as `felis serve --set` applies them (the dotted paths of `GET /api/params`, without `.value`); null or absent: none, or with `params` absent the running set's own; given with `params` absent, they replace the running set's",
                    "oneOf": [{"type": "array", "maxItems": bounds::MAX_SET_OVERRIDES,
                               "items": {"type": "string", "maxLength": bounds::MAX_SET_CHARS, "pattern": SET_PATTERN}},
                              {"type": "null"}],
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
