//! What the loop publishes: the state, metrics and events the API and the stream show.

use super::*;

/// One leg's state for the API.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct LegState {
    pub phase: Phase,
    /// Active synergies among LO, SW, TD, ST.
    pub synergies: Vec<&'static str>,
    pub contact: bool,
    /// Hip, knee, ankle (deg, the paper's angles).
    pub joints_deg: [f64; 3],
    /// Activations of IP, AB, PB, VL, Gas, TA, Sol.
    pub activations: [f64; 7],
    pub muscles: [&'static str; 7],
}

/// The latest state, as `GET /api/state` returns it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct State {
    pub t: f64,
    pub step: u64,
    pub psi: f64,
    pub rate: Rate,
    pub paused: bool,
    /// The name of the recording in progress.
    pub recording: Option<String>,
    pub fallen: bool,
    pub status: Status,
    pub support_x: f64,
    pub support_speed: f64,
    /// The running set's name (`NAME+set` with overrides).
    pub params: String,
    /// Its fingerprint (FNV-1a of the resolved set), as `felis run`'s provenance gives it.
    pub params_hash: String,
    /// The set the overrides `set` were applied to (`params` itself without overrides).
    pub params_base: String,
    /// The `PATH=VALUE` overrides of the running set, as `--set` or `POST /api/reset`'s
    /// `set` gave them.
    pub set: Vec<String>,
    pub legs: Legs<LegState>,
    pub figure: Figure,
    /// The last perturbation applied since the start or the last reset.
    pub perturbation: Option<Perturbation>,
    /// The last recording the server stopped by itself (not a client), and why; cleared
    /// when a recording starts.
    pub recording_stopped: Option<RecordingStopped>,
}

/// A recording the server stopped by itself: the file holds everything up to `t`.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct RecordingStopped {
    pub name: String,
    pub reason: String,
    /// Simulated time and step of the last data in the file.
    pub t: f64,
    pub step: u64,
}

/// The recordings the server stopped by itself, by name.
pub type StoppedRecordings = Arc<Mutex<std::collections::BTreeMap<String, RecordingStopped>>>;

/// What the event stream carries: the simulation's events and the server's own.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum LiveEvent {
    Sim(Event),
    Server(ServerEvent),
}

#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ServerEvent {
    RecordingStopped(RecordingStopped),
}

/// The stick figure as the dashboard's canvas draws it (m, world: x forward, y up), the
/// same points the Rerun logger draws.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Figure {
    /// The front support's hinge, where the spine rides on its wheels.
    pub support: [f64; 2],
    /// The hip, at the back of the pelvis: the trunk is the line support -> hip.
    pub hip: [f64; 2],
    /// Hip, knee, ankle and toe of each leg.
    #[schema(value_type = Legs<Vec<Vec<f64>>>)]
    pub legs: Legs<[[f64; 2]; 4]>,
    /// The ground's height (the rig's frame puts it at y = 0).
    pub ground_y: f64,
}

/// A perturbation as applied, so clients (the dashboard's arrow, tests) can see it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Perturbation {
    pub body: String,
    /// `impulse` (N s) or `force` (N).
    pub kind: &'static str,
    pub vector: [f64; 2],
    /// A force's duration (s); none for an impulse.
    pub duration_s: Option<f64>,
    /// Simulated time and step at which it applied.
    pub t: f64,
    pub step: u64,
    /// The point it acts at (m, world) when it applied.
    pub at: [f64; 2],
}

/// Gait metrics so far, as `GET /api/metrics` returns them.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Metrics {
    pub t: f64,
    /// Figures over the whole run after the warm-up of `felis run` (from the start until
    /// the run is longer than that).
    pub since_s: f64,
    /// Speed, lag and each leg's means and SDs: null without steps, as in `felis run`.
    #[serde(flatten)]
    pub figures: felis_sim::experiment::Figures,
    /// The last few completed steps of each leg.
    pub recent: Legs<Vec<Step>>,
    /// Joint-limit shares and muscle loads since the run began.
    pub mechanics: felis_sim::mechanics::MechanicsReport,
}

#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    pub state: State,
    pub metrics: Metrics,
    /// The session so far (`GET /api/session`, `GET /api/params`).
    #[serde(skip)]
    pub session: Session,
    /// `state` as JSON, serialised once per publication (not once per client request).
    #[serde(skip)]
    pub state_json: Arc<str>,
}

pub(super) fn leg_state(o: &felis_sim::Observation, l: usize) -> LegState {
    let leg = &o.legs[l];
    LegState {
        phase: leg.phase,
        synergies: SYNERGIES
            .iter()
            .zip(leg.synergies)
            .filter(|(_, on)| *on)
            .map(|(n, _)| *n)
            .collect(),
        contact: leg.contact,
        joints_deg: leg.joints.map(f64::to_degrees),
        activations: leg.muscles.map(|m| m.a),
        muscles: MUSCLES,
    }
}
