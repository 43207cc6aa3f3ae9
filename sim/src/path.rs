//! Musculotendon paths from cat anatomy (issue 29): a muscle's length as a polynomial in
//! the angles of the joints it spans, its moment arms the polynomial's derivatives, so
//! that length and torque always agree. The coefficients are data, fitted by
//! docs/anatomy/derive_lumped.py to the lengths the source model's own geometry gives
//! (attachment distances and angles, wrapping radii; Prilutsky-lab Model 3) over the
//! walking range; a test checks the fit against the source's sampled lengths and arms.
//! Polynomial paths are an established stand-in for wrapping geometry in limb models
//! (Menegaldo, de Toledo Fleury & Weber 2004, J Biomech 37:1447).

use crate::params::ParamError;
use crate::JOINTS;
use serde::{Deserialize, Serialize};

/// Highest power of one joint's angle in a path polynomial.
pub const MAX_DEGREE: usize = 6;

/// A path as the parameter file holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathP {
    /// Where the path comes from, and how it was derived.
    #[serde(rename = "ref")]
    pub reference: String,
    /// The joints it spans (`hip`, `knee`, `ankle`), in the order of the exponents.
    pub joints: Vec<String>,
    /// The angles the polynomial is expanded about (deg, the paper's convention).
    pub center_deg: Vec<f64>,
    /// Terms `[e_1, .., e_n, c]`: `c * prod_j (q_j - center_j)^e_j`, angles in rad, `c` in
    /// m per rad^(sum e).
    pub terms: Vec<Vec<f64>>,
}

impl PathP {
    pub fn validate(&self, path: &str) -> Result<(), ParamError> {
        let bad = |field: &str, message: String| ParamError {
            path: format!("{path}.{field}"),
            message,
        };
        let n = self.joints.len();
        if n == 0 || n > 3 {
            return Err(bad("joints", "one to three joints".into()));
        }
        for (k, j) in self.joints.iter().enumerate() {
            if !JOINTS.contains(&j.as_str()) || self.joints[..k].contains(j) {
                return Err(bad(
                    "joints",
                    format!("`{j}`: hip, knee or ankle, once each"),
                ));
            }
        }
        if self.center_deg.len() != n || self.center_deg.iter().any(|c| !c.is_finite()) {
            return Err(bad("center_deg", format!("{n} finite angles")));
        }
        if self.terms.is_empty() {
            return Err(bad("terms", "at least one term".into()));
        }
        for (k, t) in self.terms.iter().enumerate() {
            let exps_ok = t.len() == n + 1
                && t[..n]
                    .iter()
                    .all(|e| e.fract() == 0.0 && (0.0..=MAX_DEGREE as f64).contains(e));
            if !exps_ok || !t[n].is_finite() {
                return Err(bad(
                    &format!("terms[{k}]"),
                    format!("{n} whole exponents in 0..={MAX_DEGREE} and a finite coefficient"),
                ));
            }
        }
        Ok(())
    }
}

/// One term, ready to evaluate: exponent per joint (hip, knee, ankle) and coefficient.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Term {
    e: [usize; 3],
    c: f64,
}

/// A path ready to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// Expansion angles per joint (rad; 0 for joints it does not span).
    center: [f64; 3],
    /// Which joints it spans.
    spans: [bool; 3],
    terms: Vec<Term>,
}

impl Path {
    /// From a checked [`PathP`].
    pub fn from_params(p: &PathP) -> Self {
        let mut center = [0.0; 3];
        let mut spans = [false; 3];
        let index: Vec<usize> = p
            .joints
            .iter()
            .map(|j| JOINTS.iter().position(|n| n == j).expect("validated"))
            .collect();
        for (k, &j) in index.iter().enumerate() {
            center[j] = p.center_deg[k].to_radians();
            spans[j] = true;
        }
        let terms = p
            .terms
            .iter()
            .map(|t| {
                let mut e = [0; 3];
                for (k, &j) in index.iter().enumerate() {
                    e[j] = t[k] as usize;
                }
                Term {
                    e,
                    c: t[index.len()],
                }
            })
            .collect();
        Self {
            center,
            spans,
            terms,
        }
    }

    /// Musculotendon length (m) and signed moment arms `-d l / d q_j` (m; extensor > 0)
    /// at joint angles `q` (rad, extension positive).
    pub fn length_and_arms(&self, q: &[f64; 3]) -> (f64, [f64; 3]) {
        // pow[j][k] = d_j^k
        let mut pow = [[1.0; MAX_DEGREE + 1]; 3];
        for j in 0..3 {
            if self.spans[j] {
                let d = q[j] - self.center[j];
                for k in 1..=MAX_DEGREE {
                    pow[j][k] = pow[j][k - 1] * d;
                }
            }
        }
        let mut l = 0.0;
        let mut arm = [0.0; 3];
        for t in &self.terms {
            let [a, b, c] = t.e;
            l += t.c * pow[0][a] * pow[1][b] * pow[2][c];
            if a > 0 {
                arm[0] -= t.c * a as f64 * pow[0][a - 1] * pow[1][b] * pow[2][c];
            }
            if b > 0 {
                arm[1] -= t.c * b as f64 * pow[0][a] * pow[1][b - 1] * pow[2][c];
            }
            if c > 0 {
                arm[2] -= t.c * c as f64 * pow[0][a] * pow[1][b] * pow[2][c - 1];
            }
        }
        (l, arm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn knee_hip() -> PathP {
        // l = 0.1 - 0.02 (hip) + 0.01 (knee) + 0.003 hip^2 + 0.002 hip knee
        PathP {
            reference: "test".into(),
            joints: vec!["hip".into(), "knee".into()],
            center_deg: vec![60.0, 90.0],
            terms: vec![
                vec![0.0, 0.0, 0.1],
                vec![1.0, 0.0, -0.02],
                vec![0.0, 1.0, 0.01],
                vec![2.0, 0.0, 0.003],
                vec![1.0, 1.0, 0.002],
            ],
        }
    }

    #[test]
    fn length_and_arms_by_hand_and_by_differences() {
        let p = Path::from_params(&knee_hip());
        let q = [61f64.to_radians() + 0.2, 90f64.to_radians() - 0.1, 2.0];
        let (dh, dk) = (q[0] - 60f64.to_radians(), q[1] - 90f64.to_radians());
        let (l, r) = p.length_and_arms(&q);
        let want = 0.1 - 0.02 * dh + 0.01 * dk + 0.003 * dh * dh + 0.002 * dh * dk;
        assert!((l - want).abs() < 1e-15);
        // The ankle is not spanned: no arm there, whatever its angle.
        assert_eq!(r[2], 0.0);
        for j in 0..2 {
            let h = 1e-6;
            let (mut up, mut dn) = (q, q);
            up[j] += h;
            dn[j] -= h;
            let fd = -(p.length_and_arms(&up).0 - p.length_and_arms(&dn).0) / (2.0 * h);
            assert!((r[j] - fd).abs() < 1e-9, "joint {j}: {} vs {fd}", r[j]);
        }
        // Hip extension shortens it at the centre: a hip extensor.
        assert!(
            p.length_and_arms(&[60f64.to_radians(), 90f64.to_radians(), 0.0])
                .1[0]
                > 0.0
        );
    }

    #[test]
    fn malformed_paths_are_named() {
        let mut p = knee_hip();
        p.joints[1] = "elbow".into();
        assert_eq!(p.validate("m.path").unwrap_err().path, "m.path.joints");
        let mut p = knee_hip();
        p.terms[2] = vec![0.5, 1.0, 0.01];
        assert_eq!(p.validate("m.path").unwrap_err().path, "m.path.terms[2]");
        let mut p = knee_hip();
        p.center_deg.pop();
        assert_eq!(p.validate("m.path").unwrap_err().path, "m.path.center_deg");
        assert!(knee_hip().validate("m.path").is_ok());
    }
}
