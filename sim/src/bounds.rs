//! Physiological bounds: the range each body value may take, with its source.
//!
//! `params/bounds.json` holds the ranges the cat literature gives (cited) and documented
//! stand-ins. The rules, in one place:
//! - a value the spec sources `paper` is fixed at the spec's value, body or controller;
//! - a body value with an entry in the file keeps within it;
//! - any other body value (a `fallback` or `gap` without an entry) keeps within 0.5-2x of
//!   the spec's value (`fallback-range`);
//! - an optimal fibre length never exceeds the segment its muscle lies along;
//! - while walking, every fibre stays within the `operating_length` range (a fraction of its
//!   optimal length): measured in runs (`MechanicsReport::min_length`), not a value of the set.
//!
//! Controller values the spec marks `gap` are our own choices and are not bounded here.

use crate::params::{parse_json, ParamError, ParamSet, Source};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The embedded bounds file.
pub const BOUNDS_JSON: &str = include_str!("../params/bounds.json");

/// Where a range comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RangeSource {
    /// The paper's value, fixed.
    Paper,
    /// Cat data, cited in `ref`.
    Literature,
    /// No cat data found: 0.5-2x the spec's value, or the range the file documents.
    FallbackRange,
}

/// An allowed range of one value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    pub lo: f64,
    pub hi: f64,
    pub source: RangeSource,
    #[serde(rename = "ref")]
    pub reference: String,
}

impl Range {
    pub fn contains(&self, v: f64) -> bool {
        // Within rounding of a bound counts as inside (searches land on bounds exactly).
        let tol = 1e-9 * self.lo.abs().max(self.hi.abs()).max(1e-12);
        v >= self.lo - tol && v <= self.hi + tol
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct BoundsFile {
    #[allow(dead_code)]
    description: String,
    /// Muscle -> the segment its fibres lie along (`thigh`, `shank`).
    lies_along: BTreeMap<String, String>,
    operating_length: Range,
    ranges: BTreeMap<String, Range>,
}

/// The checked bounds: every ranged value of a set, by dotted path.
#[derive(Debug, Clone)]
pub struct Bounds {
    pub ranges: BTreeMap<String, Range>,
    /// The normalised fibre length x every muscle keeps within while walking.
    pub operating_length: Range,
    lies_along: BTreeMap<String, String>,
}

/// A value outside its range (or breaking a structural rule).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Violation {
    pub path: String,
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
    pub source: RangeSource,
    pub rule: String,
}

/// The fibres' operating range of the embedded bounds file, parsed once.
pub fn operating_length() -> &'static Range {
    static OP: std::sync::OnceLock<Range> = std::sync::OnceLock::new();
    OP.get_or_init(|| {
        Bounds::embedded()
            .expect("the embedded bounds file is checked by this module's tests")
            .operating_length
    })
}

impl Bounds {
    /// The embedded bounds, resolved against the spec set.
    pub fn embedded() -> Result<Self, ParamError> {
        Self::from_json(BOUNDS_JSON, &ParamSet::named("spec")?)
    }

    /// Bounds from a file's text, resolved against the spec: every body leaf and every
    /// paper leaf gets its range.
    pub fn from_json(text: &str, spec: &ParamSet) -> Result<Self, ParamError> {
        let file: BoundsFile = parse_json(text)?;
        let leaves: BTreeMap<String, crate::params::P> = spec.leaves().into_iter().collect();
        let mut ranges = BTreeMap::new();
        for (path, r) in &file.ranges {
            let Some(p) = leaves.get(path) else {
                return Err(ParamError {
                    path: format!("ranges.{path}"),
                    message: "no such parameter in the spec set".into(),
                });
            };
            if p.source == Source::Paper {
                return Err(ParamError {
                    path: format!("ranges.{path}"),
                    message: "a value of the paper is fixed; it takes no range".into(),
                });
            }
            if !(r.lo.is_finite() && r.hi.is_finite() && r.lo <= r.hi) {
                return Err(ParamError {
                    path: format!("ranges.{path}"),
                    message: format!("needs lo <= hi, got [{}, {}]", r.lo, r.hi),
                });
            }
        }
        for (path, p) in &leaves {
            let range = if p.source == Source::Paper {
                Range {
                    lo: p.value,
                    hi: p.value,
                    source: RangeSource::Paper,
                    reference: p.reference.clone().unwrap_or_else(|| "the paper".into()),
                }
            } else if let Some(r) = file.ranges.get(path) {
                r.clone()
            } else if path.starts_with("body.") {
                let (a, b) = (0.5 * p.value, 2.0 * p.value);
                Range {
                    lo: a.min(b),
                    hi: a.max(b),
                    source: RangeSource::FallbackRange,
                    reference: "no cat data: 0.5-2x the spec's value".into(),
                }
            } else {
                continue;
            };
            ranges.insert(path.clone(), range);
        }
        for (m, seg) in &file.lies_along {
            if crate::Muscle::parse(m).is_none()
                || !["thigh", "shank", "foot"].contains(&seg.as_str())
            {
                return Err(ParamError {
                    path: format!("lies_along.{m}"),
                    message: "a muscle of MUSCLES along thigh, shank or foot".into(),
                });
            }
        }
        let op = &file.operating_length;
        if !(op.lo.is_finite() && op.hi.is_finite() && 0.0 < op.lo && op.lo < 1.0 && op.hi > 1.0) {
            return Err(ParamError {
                path: "operating_length".into(),
                message: format!("needs 0 < lo < 1 < hi, got [{}, {}]", op.lo, op.hi),
            });
        }
        Ok(Self {
            ranges,
            operating_length: file.operating_length,
            lies_along: file.lies_along,
        })
    }

    /// Every value of `set` outside its range, and every fibre longer than its segment.
    pub fn check(&self, set: &ParamSet) -> Vec<Violation> {
        let leaves: BTreeMap<String, crate::params::P> = set.leaves().into_iter().collect();
        let mut out: Vec<Violation> = self
            .ranges
            .iter()
            .filter_map(|(path, r)| {
                let v = leaves.get(path)?.value;
                (!r.contains(v)).then(|| Violation {
                    path: path.clone(),
                    value: v,
                    lo: r.lo,
                    hi: r.hi,
                    source: r.source,
                    rule: match r.source {
                        RangeSource::Paper => "the paper's value".into(),
                        _ => r.reference.clone(),
                    },
                })
            })
            .collect();
        for (m, seg) in &self.lies_along {
            let (Some(l), Some(s)) = (
                leaves.get(&format!("body.muscles.{m}.length")),
                leaves.get(&format!("body.segments.{seg}.length")),
            ) else {
                continue;
            };
            if l.value > s.value {
                let path = format!("body.muscles.{m}.length");
                let rule = format!("an optimal fibre length cannot exceed the {seg} it lies along");
                // One row per value: outside its range too, the tighter bound and both rules.
                match out.iter_mut().find(|v| v.path == path) {
                    Some(v) => {
                        v.hi = v.hi.min(s.value);
                        v.rule = format!("{}; and {rule}", v.rule);
                    }
                    None => out.push(Violation {
                        path,
                        value: l.value,
                        lo: 0.0,
                        hi: s.value,
                        source: RangeSource::Literature,
                        rule,
                    }),
                }
            }
        }
        out
    }

    /// Every value of `set` within `share` of its range's width from an end of a range that
    /// has no literature source (a fit pressed into a corner that no cat data defines).
    pub fn at_uncited_edge(&self, set: &ParamSet, share: f64) -> Vec<String> {
        let leaves: BTreeMap<String, crate::params::P> = set.leaves().into_iter().collect();
        self.ranges
            .iter()
            .filter(|(_, r)| r.source == RangeSource::FallbackRange && r.hi > r.lo)
            .filter_map(|(path, r)| {
                let v = leaves.get(path)?.value;
                let margin = share * (r.hi - r.lo);
                (v <= r.lo + margin || v >= r.hi - margin).then(|| path.clone())
            })
            .collect()
    }

    /// The range of one value, if it has one.
    pub fn range(&self, path: &str) -> Option<&Range> {
        self.ranges.get(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spec_is_inside_its_own_bounds() {
        let b = Bounds::embedded().unwrap();
        let spec = ParamSet::named("spec").unwrap();
        assert_eq!(b.check(&spec), vec![]);
        // Every body value is ranged.
        for (path, _) in spec.leaves() {
            if path.starts_with("body.") {
                assert!(b.range(&path).is_some(), "{path} has no range");
            }
        }
    }

    #[test]
    fn the_old_tuned_set_is_outside_and_named() {
        let b = Bounds::embedded().unwrap();
        let v = b.check(&ParamSet::named("tuned").unwrap());
        let paths: Vec<&str> = v.iter().map(|v| v.path.as_str()).collect();
        // The knee stop 4.6 deg past neutral, its 73.9 N m/rad, TA's 14.2 cm fibre.
        for p in [
            "body.joints.limits_deg.knee.extend",
            "body.joints.limit_stiffness",
            "body.muscles.TA.length",
        ] {
            assert!(paths.contains(&p), "{p} not reported: {paths:?}");
        }
        // Each value once, even where a range and the segment rule both fail it.
        let mut once = paths.clone();
        once.sort();
        once.dedup();
        assert_eq!(once.len(), paths.len(), "{paths:?}");
        let ta = v
            .iter()
            .find(|v| v.path == "body.muscles.TA.length")
            .unwrap();
        assert!(ta.rule.contains("lies along"), "{}", ta.rule);
    }

    #[test]
    fn the_default_set_is_inside_its_bounds() {
        let b = Bounds::embedded().unwrap();
        let set = ParamSet::named(crate::params::DEFAULT_SET).unwrap();
        assert_eq!(b.check(&set), vec![]);
    }

    #[test]
    fn paper_values_are_fixed_and_fibres_fit_their_segment() {
        let b = Bounds::embedded().unwrap();
        let spec = ParamSet::named("spec").unwrap();
        let mut s = spec.clone();
        s.body.trunk.pelvis_mass.value = 1.5;
        s.body.muscles.sol.length.value = 0.11;
        let v = b.check(&s);
        assert!(v
            .iter()
            .any(|v| v.path == "body.trunk.pelvis_mass" && v.source == RangeSource::Paper));
        assert!(v
            .iter()
            .any(|v| v.path == "body.muscles.Sol.length" && v.rule.contains("shank")));
    }

    #[test]
    fn a_range_on_a_paper_value_is_refused() {
        let spec = ParamSet::named("spec").unwrap();
        let text = r#"{"description": "", "lies_along": {}, "operating_length": OP,
            "ranges": {"body.trunk.pelvis_mass": {"lo": 1, "hi": 2, "source": "literature", "ref": "x"}}}"#;
        let op = r#"{"lo": 0.5, "hi": 1.5, "source": "fallback-range", "ref": "x"}"#;
        let e = Bounds::from_json(&text.replace("OP", op), &spec).unwrap_err();
        assert_eq!(e.path, "ranges.body.trunk.pelvis_mass");
        // An operating range that excludes the optimal length is refused too.
        let text = r#"{"description": "", "lies_along": {}, "ranges": {},
            "operating_length": {"lo": 1.1, "hi": 1.5, "source": "fallback-range", "ref": "x"}}"#;
        assert_eq!(
            Bounds::from_json(text, &spec).unwrap_err().path,
            "operating_length"
        );
    }
}
