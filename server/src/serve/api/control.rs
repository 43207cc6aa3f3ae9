//! The routes that drive the run: Psi, the first step, pushes, pause, reset, rate.

use super::*;

pub(super) async fn send(st: &AppState, cmd: Command) -> Result<Json<Applied>, ApiError> {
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

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct PsiReq {
    /// Descending drive, in [0, 1].
    psi: f64,
    /// Ramp linearly to `psi` over this time (s, in [0, 3600]; 0 = at once).
    #[serde(default)]
    ramp_s: f64,
}

/// The Psi of this moment (a ramp moves it step by step) and the simulated time it holds at.
#[derive(Serialize, ToSchema)]
pub(super) struct PsiNow {
    psi: f64,
    /// Simulated time (s).
    t: f64,
}

#[utoipa::path(get, path = "/api/psi", operation_id = "getPsi", summary = "Read the descending drive Psi", responses((status = 200, description = "the descending drive Psi now (during a ramp, the ramped value), where PUT sets it", body = PsiNow)))]
pub(super) async fn get_psi(State(st): State<AppState>) -> Json<PsiNow> {
    let snap = st.live.snapshot.borrow();
    Json(PsiNow {
        psi: snap.state.psi,
        t: snap.state.t,
    })
}

#[utoipa::path(put, path = "/api/psi", operation_id = "setPsi", summary = "Set the descending drive Psi, at once or as a ramp", security((), ("bearer" = [])), request_body = PsiReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
pub(super) async fn put_psi(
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
pub(super) struct LegReq {
    /// `left` or `right`.
    leg: String,
}

#[utoipa::path(post, path = "/api/first-step", operation_id = "triggerFirstStep", summary = "Trigger a leg's first step", security((), ("bearer" = [])), request_body = LegReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
pub(super) async fn first_step(
    State(st): State<AppState>,
    Body(r): Body<LegReq>,
) -> Result<Json<Applied>, ApiError> {
    let leg = Leg::parse(&r.leg)
        .ok_or_else(|| ApiError::invalid("leg", "must be \"left\" or \"right\""))?;
    send(&st, Command::Input(Input::FirstStep { first_step: leg })).await
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct PerturbReq {
    /// `support`, `spine`, `pelvis`, or `<left|right>/<thigh|shank|foot>`.
    body: String,
    /// Impulse (N s, x forward, y up), at most 2 N s; or give `force` and `duration_s`.
    impulse: Option<[f64; 2]>,
    /// Force (N), at most 50 N.
    force: Option<[f64; 2]>,
    /// Duration of the force (s), in [0.001, 10].
    duration_s: Option<f64>,
}

#[utoipa::path(post, path = "/api/perturb", operation_id = "perturbBody", summary = "Push a body part: an impulse or a force over time", security((), ("bearer" = [])), request_body = PerturbReq, responses((status = 200, body = Applied), (status = 429, description = "too many pushes in flight (impulses waiting for the next step, or forces acting; `GET /api/limits`); `field` names `impulse` or `force`", body = ErrorBody), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
pub(super) async fn perturb(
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
pub(super) struct EmptyReq {}

#[utoipa::path(post, path = "/api/pause", operation_id = "pauseSimulation", summary = "Pause the simulation", security((), ("bearer" = [])), request_body = EmptyReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 422, description = "a field given (there are none)", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
pub(super) async fn pause(
    State(st): State<AppState>,
    Body(EmptyReq {}): Body<EmptyReq>,
) -> Result<Json<Applied>, ApiError> {
    send(&st, Command::Pause).await
}

#[utoipa::path(post, path = "/api/resume", operation_id = "resumeSimulation", summary = "Resume the simulation", security((), ("bearer" = [])), request_body = EmptyReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 422, description = "a field given (there are none)", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
pub(super) async fn resume(
    State(st): State<AppState>,
    Body(EmptyReq {}): Body<EmptyReq>,
) -> Result<Json<Applied>, ApiError> {
    send(&st, Command::Resume).await
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct ResetReq {
    /// An embedded set's name, or a whole parameter set (full or overlay) as an object;
    /// absent: the current set.
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    params: Option<Value>,
    /// `PATH=VALUE` overrides of that set, applied as `felis serve --set` applies them
    /// (at most 64). Absent: none, or with `params` absent the running set's own; given
    /// with `params` absent, they replace the running set's.
    #[serde(default)]
    set: Option<Vec<String>>,
}

#[utoipa::path(post, path = "/api/reset", operation_id = "resetSimulation", summary = "Reset the simulation, with the current or another parameter set and overrides", security((), ("bearer" = [])), request_body(content = ResetReq, description = "optional"), responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value, or a set the live loop cannot run (outside `GET /api/limits`' `params` bounds, or slower than real time in a 100 ms probe); `field` names it: `params`, `params.PATH`, or `set[i]` for the override at fault", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
pub(super) async fn reset(
    State(st): State<AppState>,
    Body(r): Body<ResetReq>,
) -> Result<Json<Applied>, ApiError> {
    if let Some(set) = &r.set {
        check_set(set)?;
    }
    let running = st.live.snapshot.borrow().session.clone();
    let base = match r.params {
        // The running set as it is: the same overrides, the same values.
        None if r.set.is_none() => None,
        None => Some(ParamSet::clone(&running.base)),
        Some(Value::String(name)) => {
            Some(ParamSet::named(&name).map_err(|e| ApiError::invalid("params", e.to_string()))?)
        }
        Some(v @ Value::Object(_)) => Some(ParamSet::from_json(&v.to_string()).map_err(|e| {
            let field = if e.path.is_empty() {
                "params".to_string()
            } else {
                format!("params.{}", e.path)
            };
            ApiError::invalid(&field, e.message)
        })?),
        Some(_) => {
            return Err(ApiError::invalid(
                "params",
                "a set name or a parameter-set object",
            ))
        }
    };
    let chosen = match base {
        None => Chosen {
            base: ParamSet::clone(&running.base),
            set: running.set.to_vec(),
            params: ParamSet::clone(&running.params),
        },
        Some(base) => {
            let set = r.set.unwrap_or_default();
            Chosen::new(base, set, crate::catalog::SET_ORIGIN).map_err(|e| {
                let field = e.index.map_or("set".to_string(), |i| format!("set[{i}]"));
                ApiError::invalid(&field, e.message)
            })?
        }
    };
    let params = &chosen.params;
    bounds::check_params(params).map_err(|(path, message)| {
        // An override that put the value there is named as such.
        let bare = path.trim_end_matches(".value");
        match chosen
            .set
            .iter()
            .rposition(|s| catalog::split_set(s).is_some_and(|(p, _)| p == bare))
        {
            Some(i) => ApiError::invalid(&format!("set[{i}]"), format!("{bare}: {message}")),
            None => ApiError::invalid(&format!("params.{path}"), message),
        }
    })?;
    // Built and probed on a blocking thread, one reset at a time (each probe takes up to
    // 100 ms of a core), so that neither the loop nor the HTTP workers wait on it.
    static ONE_AT_A_TIME: tokio::sync::Semaphore = tokio::sync::Semaphore::const_new(1);
    let _permit = ONE_AT_A_TIME
        .acquire()
        .await
        .map_err(|_| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "shutting down", None))?;
    let prepared = tokio::task::spawn_blocking(move || {
        let prepared = Prepared::new(chosen)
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

/// A reset's overrides: at most [`bounds::MAX_SET_OVERRIDES`], each at most
/// [`bounds::MAX_SET_CHARS`] characters (whether they apply is the set's to say).
fn check_set(set: &[String]) -> Result<(), ApiError> {
    if set.len() > bounds::MAX_SET_OVERRIDES {
        return Err(ApiError::invalid(
            "set",
            format!("at most {} overrides", bounds::MAX_SET_OVERRIDES),
        ));
    }
    if let Some(i) = set
        .iter()
        .position(|s| s.chars().count() > bounds::MAX_SET_CHARS)
    {
        return Err(ApiError::invalid(
            &format!("set[{i}]"),
            format!("at most {} characters", bounds::MAX_SET_CHARS),
        ));
    }
    Ok(())
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct RateReq {
    /// Simulated seconds per wall second in [0.01, 100], or "max".
    #[schema(value_type = Object)]
    rate: Value,
}

/// A command's answer.
#[derive(serde::Serialize, ToSchema)]
pub(super) struct Applied {
    /// The simulation step at whose boundary the command applied.
    applied_at_step: u64,
    ok: bool,
}

#[utoipa::path(put, path = "/api/rate", operation_id = "setRate", summary = "Set the rate: simulated seconds per wall second, or max", security((), ("bearer" = [])), request_body = RateReq, responses((status = 200, body = Applied), (status = 400, description = "malformed JSON", body = ErrorBody), (status = 401, description = "a token is configured and this request lacks it", body = ErrorBody), (status = 413, description = "body over 256 kB", body = ErrorBody), (status = 422, description = "an invalid value; `field` names it", body = ErrorBody), (status = 503, description = "the simulation loop has stopped (shutting down)", body = ErrorBody)))]
pub(super) async fn put_rate(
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
