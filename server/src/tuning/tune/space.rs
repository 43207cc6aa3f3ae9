//! The search space: the shipped space files, a space file's free parameters with their
//! bounds and scale, checked against the base set, and the map from search coordinates to
//! values.

use super::objective::Objective;
use anyhow::Result;
use felis_sim::params::{parse_json, Source, P};
use felis_sim::ParamSet;
use serde::{Deserialize, Serialize};

/// The shipped search spaces (`server/tune/`), embedded so `--space NAME` works from any
/// folder.
pub const SPACES: [(&str, &str); 17] = [
    ("space", include_str!("../../../tune/space.json")),
    ("space-walk", include_str!("../../../tune/space-walk.json")),
    (
        "space-physio",
        include_str!("../../../tune/space-physio.json"),
    ),
    (
        "space-physio2",
        include_str!("../../../tune/space-physio2.json"),
    ),
    (
        "space-physio3",
        include_str!("../../../tune/space-physio3.json"),
    ),
    (
        "space-physio4",
        include_str!("../../../tune/space-physio4.json"),
    ),
    (
        "space-physio5",
        include_str!("../../../tune/space-physio5.json"),
    ),
    (
        "space-physio6",
        include_str!("../../../tune/space-physio6.json"),
    ),
    (
        "space-physio7",
        include_str!("../../../tune/space-physio7.json"),
    ),
    (
        "space-physio8",
        include_str!("../../../tune/space-physio8.json"),
    ),
    (
        "space-physio9",
        include_str!("../../../tune/space-physio9.json"),
    ),
    (
        "space-physio10",
        include_str!("../../../tune/space-physio10.json"),
    ),
    // The first search on the cat's leg (issue 29; docs/cat-leg.md).
    (
        "space-catleg1",
        include_str!("../../../tune/space-catleg1.json"),
    ),
    // The second, on cat-leg-cal: the afferents' calibration freed too.
    (
        "space-catleg2",
        include_str!("../../../tune/space-catleg2.json"),
    ),
    // The third: the second's values on cat-leg-load (the load sensor on f_Gas).
    (
        "space-catleg3",
        include_str!("../../../tune/space-catleg3.json"),
    ),
    // The fourth: space-physio10's values on floor-p10 (the force-length floor alone).
    (
        "space-floor1",
        include_str!("../../../tune/space-floor1.json"),
    ),
    // The fifth: space-floor1's values on floor-tendons (tendons and the PEP rule too).
    (
        "space-tendons1",
        include_str!("../../../tune/space-tendons1.json"),
    ),
];

/// The default space: the second physiological objective.
pub const DEFAULT_SPACE: &str = "space-physio2";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    #[default]
    Linear,
    /// For positive values spanning a factor: equal steps are equal ratios.
    Log,
}

/// One free parameter as the file gives it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FreeEntry {
    pub path: String,
    pub lo: f64,
    pub hi: f64,
    #[serde(default)]
    pub scale: Scale,
    /// A value the paper states is refused unless the entry says so explicitly.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub allow_paper: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpaceFile {
    #[serde(default)]
    description: String,
    /// An embedded set name (the output is an overlay on it).
    #[serde(default = "default_base")]
    base: String,
    /// Initial step size in normalised coordinates.
    #[serde(default = "default_sigma0")]
    sigma0: f64,
    /// Population size; default 4 + floor(3 ln n).
    #[serde(default)]
    lambda: Option<usize>,
    #[serde(default)]
    objective: Objective,
    /// Every free bound must lie inside the value's physiological range
    /// (sim/params/bounds.json). `false` only to reproduce the searches made before the
    /// bounds existed; a set found that way fails `felis params --check`.
    #[serde(default = "yes")]
    physiological: bool,
    free: Vec<FreeEntry>,
}

fn yes() -> bool {
    true
}

fn default_base() -> String {
    "spec".into()
}
fn default_sigma0() -> f64 {
    0.2
}

/// A free parameter, checked against the base set.
#[derive(Debug, Clone, PartialEq)]
pub struct Free {
    pub entry: FreeEntry,
    /// The base set's leaf (its value is the search's start).
    pub start: P,
}

impl Free {
    /// The one map from a search coordinate to a parameter value (clamped into [lo, hi]).
    pub fn value(&self, u: f64) -> f64 {
        let (lo, hi, u) = (self.entry.lo, self.entry.hi, u.clamp(0.0, 1.0));
        // The bounds themselves exactly.
        if u == 0.0 || u == 1.0 {
            return if u == 0.0 { lo } else { hi };
        }
        match self.entry.scale {
            Scale::Linear => lo + u * (hi - lo),
            // Within rounding of the bounds: exp(ln(x)) need not give x back.
            Scale::Log => (lo.ln() + u * (hi / lo).ln()).exp().clamp(lo, hi),
        }
    }

    /// Its inverse, for the start.
    pub fn coord(&self, value: f64) -> f64 {
        let (lo, hi) = (self.entry.lo, self.entry.hi);
        match self.entry.scale {
            Scale::Linear => (value - lo) / (hi - lo),
            Scale::Log => (value / lo).ln() / (hi / lo).ln(),
        }
    }
}

/// A checked space file.
#[derive(Debug, Clone)]
pub struct Space {
    /// Where it came from (for messages and the report).
    pub origin: String,
    /// FNV-1a of the file's text: a checkpoint belongs to one space file.
    pub hash: String,
    pub description: String,
    pub base_name: String,
    pub base: ParamSet,
    pub sigma0: f64,
    pub lambda: Option<usize>,
    pub objective: Objective,
    pub free: Vec<Free>,
}

/// A free value's own rules: not a value of the paper unless allowed, `lo < hi` (and
/// `lo > 0` on a log scale), inside the physiological range when the space keeps it, and
/// the start value inside its bounds. An error names the entry's field.
fn check_free(
    e: &FreeEntry,
    start: &P,
    bounds: &felis_sim::bounds::Bounds,
    physiological: bool,
) -> Result<(), (&'static str, String)> {
    if start.source == Source::Paper && !e.allow_paper {
        return Err((
            "path",
            format!(
                "{} is a value of the paper; add \"allow_paper\": true to free it",
                e.path
            ),
        ));
    }
    if !(e.lo.is_finite() && e.hi.is_finite() && e.lo < e.hi) {
        return Err((
            "lo",
            format!("bounds must satisfy lo < hi, got [{}, {}]", e.lo, e.hi),
        ));
    }
    if e.scale == Scale::Log && e.lo <= 0.0 {
        return Err(("lo", "a log scale needs lo > 0".into()));
    }
    if let Some(r) = bounds.range(&e.path).filter(|_| physiological) {
        if !(r.contains(e.lo) && r.contains(e.hi)) {
            return Err((
                "lo",
                format!(
                    "[{}, {}] leaves the physiological range [{}, {}] of {} ({}); narrow it, or set \"physiological\": false to search outside the bounds",
                    e.lo, e.hi, r.lo, r.hi, e.path, r.reference
                ),
            ));
        }
    }
    if !(e.lo..=e.hi).contains(&start.value) {
        return Err((
            "lo",
            format!(
                "the start value {} of {} is outside [{}, {}]",
                start.value, e.path, e.lo, e.hi
            ),
        ));
    }
    Ok(())
}

impl Space {
    /// Parse and check a space file; errors name the file and the entry
    /// (`server/tune/space.json: free[3].path: unknown parameter body.muscles.XX.fmax`).
    pub fn from_json(origin: &str, text: &str) -> Result<Self> {
        let fail = |path: String, msg: String| anyhow::anyhow!("{origin}: {path}: {msg}");
        let f: SpaceFile = parse_json(text).map_err(|e| {
            if e.path.is_empty() {
                anyhow::anyhow!("{origin}: {}", e.message)
            } else {
                fail(e.path, e.message)
            }
        })?;
        let base = ParamSet::named(&f.base).map_err(|e| fail("base".into(), e.to_string()))?;
        if !(f.sigma0.is_finite() && f.sigma0 > 0.0 && f.sigma0 <= 1.0) {
            return Err(fail("sigma0".into(), "must be in (0, 1]".into()));
        }
        if f.lambda.is_some_and(|l| l < 2) {
            return Err(fail("lambda".into(), "must be >= 2".into()));
        }
        f.objective
            .check()
            .map_err(|(p, m)| fail(format!("objective.{p}"), m))?;
        if f.free.is_empty() {
            return Err(fail("free".into(), "needs at least one parameter".into()));
        }
        let leaves: std::collections::BTreeMap<String, P> = base.leaves().into_iter().collect();
        let bounds = felis_sim::bounds::Bounds::embedded()?;
        let mut free: Vec<Free> = Vec::new();
        for (i, e) in f.free.into_iter().enumerate() {
            let at = |field: &str| format!("free[{i}].{field}");
            let Some(start) = leaves.get(&e.path) else {
                return Err(fail(at("path"), format!("unknown parameter {}", e.path)));
            };
            if free.iter().any(|q| q.entry.path == e.path) {
                return Err(fail(at("path"), format!("{} is listed twice", e.path)));
            }
            check_free(&e, start, &bounds, f.physiological)
                .map_err(|(field, m)| fail(at(field), m))?;
            free.push(Free {
                entry: e,
                start: start.clone(),
            });
        }
        Ok(Self {
            origin: origin.to_string(),
            hash: felis_sim::params::fnv1a(text),
            description: f.description,
            base_name: f.base,
            base,
            sigma0: f.sigma0,
            lambda: f.lambda,
            objective: f.objective,
            free,
        })
    }

    /// A space by embedded name or file (the catalog's rule); None: the default.
    pub fn load(name: Option<&str>) -> Result<Self> {
        let name = name.unwrap_or(DEFAULT_SPACE);
        let (origin, text) = crate::catalog::resolve("search space", name, &SPACES, "server/tune")?;
        Self::from_json(&origin, &text)
    }

    /// The start in search coordinates.
    pub fn start(&self) -> Vec<f64> {
        self.free.iter().map(|f| f.coord(f.start.value)).collect()
    }

    /// The free values at a point (clamped into the box).
    pub fn values(&self, u: &[f64]) -> Vec<f64> {
        self.free.iter().zip(u).map(|(f, &u)| f.value(u)).collect()
    }

    /// The base set with the free values replaced.
    pub fn params(&self, values: &[f64], reference: Option<&str>) -> Result<ParamSet> {
        let leaves: Vec<(String, P)> = self
            .free
            .iter()
            .zip(values)
            .map(|(f, &v)| {
                (
                    f.entry.path.clone(),
                    P {
                        value: v,
                        source: Source::Tuned,
                        reference: reference.map(str::to_string),
                    },
                )
            })
            .collect();
        self.base
            .with_values(&leaves)
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.origin))
    }
}

/// Squared distance of a point outside the box [0, 1]^n.
pub(super) fn outside(u: &[f64]) -> f64 {
    u.iter().map(|&x| (x - x.clamp(0.0, 1.0)).powi(2)).sum()
}

#[cfg(test)]
mod tests {
    use super::super::objective::Part;
    use super::*;

    fn err_of(text: &str) -> String {
        Space::from_json("s.json", text).unwrap_err().to_string()
    }

    #[test]
    fn the_default_space_is_valid_and_frees_no_paper_value() {
        let s = Space::load(None).unwrap();
        assert_eq!(s.base_name, "spec");
        assert!((20..=60).contains(&s.free.len()), "{}", s.free.len());
        for f in &s.free {
            assert_ne!(f.start.source, Source::Paper, "{}", f.entry.path);
            let u = f.coord(f.start.value);
            assert!((0.0..=1.0).contains(&u));
            assert!((f.value(u) - f.start.value).abs() <= 1e-12 * f.start.value.abs().max(1.0));
        }
    }

    /// results.md names its held-out spaces by hand: every shipped space whose objective
    /// weighs cat data or the toe's swing height must be among them, by file name.
    #[test]
    fn results_name_every_space_that_weighs_a_held_out_quantity() {
        let text = crate::study::report::fitted::search_objectives_text();
        for (name, _) in SPACES {
            let w = &Space::load(Some(name)).unwrap().objective.weights;
            if w[Part::Cat] > 0.0 || w[Part::SwingHeight] > 0.0 {
                let file = format!("{name}.json");
                assert!(
                    text.match_indices(&file).any(|(i, _)| {
                        !text[..i].ends_with('-')
                            && !text[..i].ends_with(|c: char| c.is_alphanumeric())
                    }),
                    "results.md's held-out text does not name {file}"
                );
            }
        }
    }

    #[test]
    fn every_shipped_space_loads_by_name_as_from_its_file() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tune");
        let mut files: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter_map(|f| f.strip_suffix(".json").map(String::from))
            .collect();
        files.sort();
        let mut names: Vec<String> = SPACES.iter().map(|(n, _)| n.to_string()).collect();
        names.sort();
        assert_eq!(files, names, "server/tune/ and SPACES list the same spaces");
        for (name, _) in SPACES {
            let file = format!("{dir}/{name}.json");
            let (a, b) = (
                Space::load(Some(name)).unwrap(),
                Space::load(Some(&file)).unwrap(),
            );
            assert_eq!(
                (a.hash, a.origin),
                (b.hash, format!("server/tune/{name}.json"))
            );
        }
        let e = Space::load(Some("nonesuch")).unwrap_err().to_string();
        assert!(e.contains("nonesuch") && e.contains("space-physio2"), "{e}");
    }

    #[test]
    fn the_walking_space_frees_the_same_values_and_weighs_short_cycles() {
        let space = |name: &str| {
            let path = format!("{}/tune/{name}", env!("CARGO_MANIFEST_DIR"));
            Space::load(Some(&path)).unwrap()
        };
        let (default, s) = (space("space.json"), space("space-walk.json"));
        let paths = |s: &Space| {
            s.free
                .iter()
                .map(|f| f.entry.path.clone())
                .collect::<Vec<_>>()
        };
        assert_eq!(paths(&s), paths(&default));
        assert_eq!(s.objective.weights[Part::ShortPeriod], 100.0);
        assert_eq!(s.objective.weights[Part::Alternation], 100.0);
        assert_eq!(default.objective.weights[Part::ShortPeriod], 0.0);
    }

    #[test]
    fn the_default_space_is_physiological_and_holds_out_the_study() {
        let s = Space::load(None).unwrap();
        let bounds = felis_sim::bounds::Bounds::embedded().unwrap();
        for f in &s.free {
            if let Some(r) = bounds.range(&f.entry.path) {
                assert!(
                    r.contains(f.entry.lo) && r.contains(f.entry.hi),
                    "{}",
                    f.entry.path
                );
            }
        }
        let w = &s.objective.weights;
        // No cat data and no trend of the study in the objective.
        assert_eq!((w[Part::Cat], w[Part::ShortPeriod]), (0.0, 0.0));
        assert!(!s.objective.step_quality);
        assert!(w[Part::Robustness] > 0.0 && w[Part::PsiSteps] > 0.0 && w[Part::LimitShare] > 0.0);
        assert!(w[Part::SwingHeight] > 0.0 && s.objective.high_psi.contains(&1.0));
        let p = &s.objective.pushes;
        assert!(p.phases >= 8 && p.impulses.len() >= 2);
    }

    #[test]
    fn the_embedded_default_is_the_shipped_search_result() {
        // sim/params/physio-p*.json are copies of the searches' outputs in docs/searches/.
        for name in ["physio-p1", "physio-p3", "physio-p9", "physio-p10"] {
            let shipped = format!(
                "{}/../docs/searches/{name}.json",
                env!("CARGO_MANIFEST_DIR")
            );
            let text = std::fs::read_to_string(shipped).unwrap();
            assert_eq!(
                ParamSet::from_json(&text).unwrap(),
                ParamSet::named(name).unwrap(),
                "{name}"
            );
        }
        assert_eq!(felis_sim::params::DEFAULT_SET, "physio-p10");
    }

    #[test]
    fn coordinates_map_onto_the_bounds() {
        let free = |scale| Free {
            entry: FreeEntry {
                path: "x".into(),
                lo: 10.0,
                hi: 1000.0,
                scale,
                allow_paper: false,
            },
            start: P::new(100.0, Source::Fallback),
        };
        let log = free(Scale::Log);
        assert!((log.value(0.5) - 100.0).abs() < 1e-9);
        assert!((log.coord(100.0) - 0.5).abs() < 1e-12);
        assert_eq!(log.value(-3.0), 10.0);
        assert!((log.value(7.0) - 1000.0).abs() < 1e-9);
        let lin = free(Scale::Linear);
        assert_eq!(lin.value(0.5), 505.0);
        assert_eq!(outside(&[0.5, 1.5, -0.5]), 0.5);
    }

    #[test]
    fn bad_space_files_are_clear_errors() {
        let one = |entry: &str| {
            format!(
                r#"{{"free": [{{"path": "body.muscles.IP.fmax", "lo": 60, "hi": 170}}, {entry}]}}"#
            )
        };
        let cases = [
            (one(r#"{"path": "body.muscles.XX.fmax", "lo": 1, "hi": 2}"#), "s.json: free[1].path: unknown parameter body.muscles.XX.fmax"),
            (one(r#"{"path": "body.muscles.VL.fmax", "lo": 300, "hi": 100}"#), "s.json: free[1].lo: bounds must satisfy lo < hi, got [300, 100]"),
            (one(r#"{"path": "body.muscles.VL.fmax", "lo": 200, "hi": 300}"#), "s.json: free[1].lo: the start value 160 of body.muscles.VL.fmax is outside [200, 300]"),
            (one(r#"{"path": "controller.moss.synergies.ST.feedforward.AB", "lo": -1, "hi": 1, "scale": "log"}"#), "s.json: free[1].lo: a log scale needs lo > 0"),
            (one(r#"{"path": "body.muscles.PB.x0", "lo": 0.5, "hi": 1}"#), "s.json: free[1].path: body.muscles.PB.x0 is a value of the paper; add \"allow_paper\": true to free it"),
            (one(r#"{"path": "body.muscles.IP.fmax", "lo": 60, "hi": 170}"#), "s.json: free[1].path: body.muscles.IP.fmax is listed twice"),
            (one(r#"{"path": "body.muscles.VL.fmax", "lo": 80, "hi": 640}"#), "s.json: free[1].lo: [80, 640] leaves the physiological range [140, 370] of body.muscles.VL.fmax"),
            (one(r#"{"path": "body.muscles.VL.fmax", "lo": 100, "hi": 300, "scael": "log"}"#), "s.json: free[1].scael: unknown field `scael`"),
            (one(r#"{"path": "body.muscles.VL.fmax", "hi": 300}"#), "s.json: free[1].lo: missing field `lo`"),
            (r#"{"free": []}"#.to_string(), "s.json: free: needs at least one parameter"),
            (r#"{"base": "nope", "free": []}"#.to_string(), "s.json: base: no parameter set named `nope`"),
            (r#"{"objective": {"psi": [0.3, 0.1]}, "free": []}"#.to_string(), "s.json: objective.psi: values must increase"),
            (r#"{"objective": {"weights": {"fall": -1}}, "free": []}"#.to_string(), "s.json: objective.weights.fall: must be >= 0"),
            (r#"{"objective": {"psi_step_hold_s": 0}, "free": []}"#.to_string(), "s.json: objective.psi_step_hold_s: must be in (0, 60] s"),
            (r#"{"objective": {"psi_step_phases": 0}, "free": []}"#.to_string(), "s.json: objective.psi_step_phases: must be in 1..=24"),
            ("{not json".to_string(), "s.json: invalid JSON"),
        ];
        for (text, want) in cases {
            let e = err_of(&text);
            assert!(e.starts_with(want), "{text}\n got: {e}\nwant: {want}");
        }
        // Freed explicitly, outside the physiological bounds, a paper value is accepted.
        let ok = one(r#"{"path": "body.muscles.PB.x0", "lo": 0.5, "hi": 1, "allow_paper": true}"#)
            .replacen('{', r#"{"physiological": false, "#, 1);
        assert_eq!(Space::from_json("s.json", &ok).unwrap().free.len(), 2);
    }
}
