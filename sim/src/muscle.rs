//! Hill-type muscles (Eq. 1) with Brown, Scott & Loeb (1996) curves, and their geometry:
//! constant lever arms and rigid tendons (the paper's structure, musculoskeletal.md s3), or
//! anatomical paths ([`crate::path`]) and series-elastic tendons ([`Tendons`]).

use crate::params::{Action, BodyParams, MuscleModelP};
use crate::JOINTS;

/// The shared curve constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Curves {
    pub beta: f64,
    pub omega: f64,
    pub rho: f64,
    pub vmax: f64,
    pub cv0: f64,
    pub cv1: f64,
    pub av0: f64,
    pub av1: f64,
    pub av2: f64,
    pub bv: f64,
    pub c1: f64,
    pub k1: f64,
    pub lr1: f64,
    pub xmax: f64,
    /// `(x_min, width)` of the force-length floor; None: BSL clamped at x = 0.
    pub fl_floor: Option<(f64, f64)>,
}

impl Curves {
    pub fn from_params(p: &MuscleModelP) -> Self {
        Self {
            beta: p.beta.value,
            omega: p.omega.value,
            rho: p.rho.value,
            vmax: p.vmax.value,
            cv0: p.cv0.value,
            cv1: p.cv1.value,
            av0: p.av0.value,
            av1: p.av1.value,
            av2: p.av2.value,
            bv: p.bv.value,
            c1: p.c1.value,
            k1: p.k1.value,
            lr1: p.lr1.value,
            xmax: p.xmax.value,
            fl_floor: p.fl_floor.as_ref().map(|f| (f.x_min.value, f.width.value)),
        }
    }

    /// Force-length: `exp(-|(x^beta - 1) / omega|^rho)`, times the floor's smoothstep
    /// `s^2 (3 - 2 s)`, `s = clamp((x - x_min) / width, 0, 1)`, where the set has one.
    pub fn fl(&self, x: f64) -> f64 {
        let x = x.max(0.0);
        let ramp = match self.fl_floor {
            Some((x_min, width)) => {
                let s = ((x - x_min) / width).clamp(0.0, 1.0);
                if s == 0.0 {
                    return 0.0;
                }
                s * s * (3.0 - 2.0 * s)
            }
            None => 1.0,
        };
        ramp * (-((x.powf(self.beta) - 1.0) / self.omega)
            .abs()
            .powf(self.rho))
        .exp()
    }

    /// Force-velocity; `v` is the normalised speed, positive while lengthening.
    pub fn fv(&self, x: f64, v: f64) -> f64 {
        if v <= 0.0 {
            // Past Vmax the muscle cannot shorten any faster: no active force.
            if v <= self.vmax {
                return 0.0;
            }
            (self.vmax - v) / (self.vmax + (self.cv0 + self.cv1 * x) * v)
        } else {
            (self.bv - (self.av0 + self.av1 * x + self.av2 * x * x) * v) / (self.bv + v)
        }
    }

    /// dFV/dv, for the implicit treatment of the muscles' velocity dependence.
    pub fn fv_slope(&self, x: f64, v: f64) -> f64 {
        if v <= 0.0 {
            if v <= self.vmax {
                return 0.0;
            }
            let k = self.cv0 + self.cv1 * x;
            -self.vmax * (1.0 + k) / (self.vmax + k * v).powi(2)
        } else {
            let a = self.av0 + self.av1 * x + self.av2 * x * x;
            -self.bv * (a + 1.0) / (self.bv + v).powi(2)
        }
    }

    /// Passive parallel element: `c1 k1 ln(1 + exp((x / xmax - Lr1) / k1))`.
    pub fn fpe(&self, x: f64) -> f64 {
        let z = (x / self.xmax - self.lr1) / self.k1;
        // ln(1 + e^z) without overflow for large z.
        let softplus = if z > 30.0 { z } else { z.exp().ln_1p() };
        self.c1 * self.k1 * softplus
    }

    /// Normalised force `max(a FL FV + FPE, 0)` (Eq. 1 without fmax).
    pub fn force(&self, a: f64, x: f64, v: f64) -> f64 {
        self.force_with(a, x, v, self.fl(x))
    }

    /// The same with FL(x) already known (the step computes it once per muscle).
    fn force_with(&self, a: f64, x: f64, v: f64, fl: f64) -> f64 {
        (a * fl * self.fv(x, v) + self.fpe(x)).max(0.0)
    }
}

/// One muscle: strength, geometry and tendon.
#[derive(Debug, Clone, PartialEq)]
pub struct Muscle {
    pub fmax: f64,
    /// Optimal fibre length (m).
    pub l_opt: f64,
    pub geometry: Geometry,
    /// Tendon slack length (m); 0 without a tendon of its own (the constant-arm sets).
    pub tendon_slack: f64,
    /// cos of the pennation angle (kept constant: rigid pennation).
    pub cos_penn: f64,
}

/// How a muscle's length follows the joints.
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    /// The paper's form (musculoskeletal.md s3): constant lever arms, `x = x0 - sum_j
    /// (r_j / L) (q_j - q_j_neutral)`. `arm` is the signed lever arm `s_mj r_mj` (m,
    /// extensor > 0), `arm_over_l` the same over the optimal length.
    ConstantArms {
        x0: f64,
        arm: [f64; 3],
        arm_over_l: [f64; 3],
    },
    /// Musculotendon length and moment arms as functions of the joint angles, from a cat
    /// hind-limb model's attachments and wrapping radii (see [`crate::path`]).
    Path(crate::path::Path),
}

/// The muscle's state in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct MuscleState {
    /// Activation.
    pub a: f64,
    /// Normalised fibre length.
    pub x: f64,
    /// Normalised fibre speed (1/s), positive while lengthening.
    pub v: f64,
    /// Force along the tendon (N).
    pub f: f64,
    /// FL(x), kept for the step's damping (not an observable of its own).
    #[serde(skip)]
    pub fl: f64,
    /// Signed moment arm per joint (m, extensor > 0) and the same over `L cos(pennation)`:
    /// how the fibre's speed follows each joint's. Kept for the torques and the damping.
    #[serde(skip)]
    pub r: [f64; 3],
    #[serde(skip)]
    pub r_over_l: [f64; 3],
    /// Musculotendon length (m), kept for the compliant tendon's step.
    #[serde(skip)]
    pub l_mt: f64,
}

/// Series-elastic tendons (issue 29; the paper's own remedy for its speed ceiling,
/// sec. 6.3): the tendon curve of De Groote et al. (2016, Ann Biomed Eng 44:2922),
/// `f_T = 0.2 exp(kT (l_T / l_Ts - 0.995)) - 0.25` (clipped at 0; linear past fmax), in series with the
/// fibre, in the damped-equilibrium form of Millard et al. (2013, J Biomech Eng
/// 135:021005) with rigid pennation: `f_T / cos(alpha) = a FL FV + FPE + beta v`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tendons {
    pub kt: f64,
    /// Fibre damping beta (normalised force per optimal length per second).
    pub beta: f64,
}

impl Tendons {
    /// The normalised tendon length where the curve reaches fmax; beyond it the curve goes
    /// on along its tangent (linear, as tendons are past their toe region; Zajac 1989), so
    /// that a fibre that cannot follow a fast joint never meets an exponential force.
    fn l_fmax(&self) -> f64 {
        0.995 + 6.25f64.ln() / self.kt
    }

    /// Normalised tendon force at normalised tendon length `lt` (l_T / l_Ts).
    pub fn force(&self, lt: f64) -> f64 {
        let l1 = self.l_fmax();
        if lt > l1 {
            1.0 + 1.25 * self.kt * (lt - l1)
        } else {
            (0.2 * (self.kt * (lt - 0.995)).exp() - 0.25).max(0.0)
        }
    }

    /// d force / d lt.
    fn slope(&self, lt: f64) -> f64 {
        if lt > self.l_fmax() {
            1.25 * self.kt
        } else if self.force(lt) > 0.0 {
            0.2 * self.kt * (self.kt * (lt - 0.995)).exp()
        } else {
            0.0
        }
    }
}

/// The fibres of one leg with compliant tendons: lengths (m) and the last step's
/// normalised speeds. Unused with rigid tendons.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Fibres {
    pub l: [f64; 7],
    pub v: [f64; 7],
}

/// The seven muscles of one leg.
#[derive(Debug, Clone, PartialEq)]
pub struct MuscleSet {
    pub curves: Curves,
    pub muscles: [Muscle; 7],
    /// Neutral joint angles (rad), hip, knee, ankle.
    pub neutral: [f64; 3],
    /// None: rigid tendons, the paper's structure.
    pub tendons: Option<Tendons>,
}

impl MuscleSet {
    pub fn from_params(b: &BodyParams) -> Self {
        let neutral = b.neutral_deg.as_array().map(|p| p.value.to_radians());
        let muscles = b.muscles.as_array().map(|m| {
            let geometry = match &m.path {
                Some(path) => Geometry::Path(crate::path::Path::from_params(path)),
                None => {
                    let mut arm = [0.0; 3];
                    for (j, name) in JOINTS.iter().enumerate() {
                        if let Some(a) = m.arms.get(*name) {
                            let s = match a.acts {
                                Action::Extend => 1.0,
                                Action::Flex => -1.0,
                            };
                            arm[j] = s * a.r.value;
                        }
                    }
                    Geometry::ConstantArms {
                        x0: m.x0.as_ref().map_or(1.0, |x| x.value),
                        arm_over_l: arm.map(|r| r / m.length.value),
                        arm,
                    }
                }
            };
            Muscle {
                fmax: m.fmax.value,
                l_opt: m.length.value,
                geometry,
                tendon_slack: m.tendon_slack.as_ref().map_or(0.0, |t| t.value),
                cos_penn: m
                    .pennation_deg
                    .as_ref()
                    .map_or(1.0, |p| p.value.to_radians().cos()),
            }
        });
        Self {
            curves: Curves::from_params(&b.muscle_model),
            muscles,
            neutral,
            tendons: b.muscle_model.tendon.as_ref().map(|t| Tendons {
                kt: t.kt.value,
                beta: t.fibre_damping.value,
            }),
        }
    }

    /// Musculotendon length (m) and signed moment arms `-d l_MT / d q` (m) of muscle `m`.
    pub fn path(&self, m: &Muscle, q: &[f64; 3]) -> (f64, [f64; 3]) {
        match &m.geometry {
            Geometry::ConstantArms { x0, arm, .. } => {
                let mut l = m.l_opt * x0 * m.cos_penn + m.tendon_slack;
                for j in 0..3 {
                    l -= arm[j] * (q[j] - self.neutral[j]);
                }
                (l, *arm)
            }
            Geometry::Path(p) => p.length_and_arms(q),
        }
    }

    /// Each fibre's normalised length at the neutral posture with its tendon at slack
    /// length (x0 on constant arms).
    pub fn neutral_lengths(&self) -> [f64; 7] {
        self.muscles.each_ref().map(|m| match &m.geometry {
            Geometry::ConstantArms { x0, .. } => *x0,
            Geometry::Path(_) => {
                let (l_mt, _) = self.path(m, &self.neutral);
                (l_mt - m.tendon_slack) / (m.l_opt * m.cos_penn)
            }
        })
    }

    /// Lengths, speeds and forces from joint angles `q` and velocities `qd` (extension
    /// positive, rad), activations `a` and, with compliant tendons, the fibres' state.
    pub fn states(
        &self,
        q: &[f64; 3],
        qd: &[f64; 3],
        a: &[f64; 7],
        fibres: &Fibres,
    ) -> [MuscleState; 7] {
        let mut out = [MuscleState::default(); 7];
        for (i, m) in self.muscles.iter().enumerate() {
            out[i] = match (&m.geometry, &self.tendons) {
                // The paper's muscle, written as it always was (older sets stay
                // bit-identical).
                (
                    Geometry::ConstantArms {
                        x0,
                        arm,
                        arm_over_l,
                    },
                    None,
                ) => {
                    let mut x = *x0;
                    let mut v = 0.0;
                    for j in 0..3 {
                        x -= arm_over_l[j] * (q[j] - self.neutral[j]);
                        v -= arm_over_l[j] * qd[j];
                    }
                    let fl = self.curves.fl(x);
                    MuscleState {
                        a: a[i],
                        x,
                        v,
                        f: m.fmax * self.curves.force_with(a[i], x, v, fl),
                        fl,
                        r: *arm,
                        r_over_l: *arm_over_l,
                        l_mt: 0.0,
                    }
                }
                // A rigid tendon on a path: the fibre takes all of the length beyond
                // the tendon's slack length.
                (_, None) => {
                    let (l_mt, r) = self.path(m, q);
                    let scale = 1.0 / (m.l_opt * m.cos_penn);
                    let x = (l_mt - m.tendon_slack) * scale;
                    let r_over_l = r.map(|r| r * scale);
                    let v = -(0..3).map(|j| r_over_l[j] * qd[j]).sum::<f64>();
                    let fl = self.curves.fl(x);
                    MuscleState {
                        a: a[i],
                        x,
                        v,
                        f: m.fmax * self.curves.force_with(a[i], x, v, fl),
                        fl,
                        r,
                        r_over_l,
                        l_mt,
                    }
                }
                // A compliant tendon: its stretch gives the force.
                (_, Some(t)) => {
                    let (l_mt, r) = self.path(m, q);
                    let lt = (l_mt - fibres.l[i] * m.cos_penn) / m.tendon_slack;
                    let x = fibres.l[i] / m.l_opt;
                    MuscleState {
                        a: a[i],
                        x,
                        v: fibres.v[i],
                        f: m.fmax * t.force(lt),
                        fl: self.curves.fl(x),
                        r,
                        // The force follows the joints through the tendon's stretch, not
                        // the fibre's speed: no damping term.
                        r_over_l: [0.0; 3],
                        l_mt,
                    }
                }
            };
        }
        out
    }

    /// The fibres at rest in posture `q` with no activation: each fibre where its passive
    /// force balances its tendon's (a slack tendon leaves the fibre at the optimal length
    /// or shorter, as the path allows).
    pub fn rest(&self, q: &[f64; 3]) -> Fibres {
        let mut f = Fibres::default();
        let Some(t) = self.tendons else { return f };
        for (i, m) in self.muscles.iter().enumerate() {
            let (l_mt, _) = self.path(m, q);
            let residual = |l: f64| {
                self.curves.fpe(l / m.l_opt)
                    - t.force((l_mt - l * m.cos_penn) / m.tendon_slack) / m.cos_penn
            };
            let (mut lo, mut hi) = (0.0, (l_mt / m.cos_penn).max(0.0));
            if residual(hi) <= 0.0 || hi <= 0.0 {
                f.l[i] = hi;
                continue;
            }
            for _ in 0..100 {
                let mid = 0.5 * (lo + hi);
                if residual(mid) > 0.0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            f.l[i] = 0.5 * (lo + hi);
        }
        f
    }

    /// Advance the fibres of one leg by `dt` (compliant tendons; a no-op with rigid ones),
    /// from the lengths `states` computed this step: backward Euler on the damped
    /// equilibrium `f_T / cos(alpha) = a FL FV + FPE + beta v` in the fibre's speed and the
    /// tendon's stretch (the stiff parts), with FL and FPE at the step's start (they change
    /// little in one step); solved for the new fibre length by Newton's method in a bracket,
    /// from the last step's speed.
    pub fn advance(&self, fibres: &mut Fibres, states: &[MuscleState; 7], dt: f64) {
        let Some(t) = self.tendons else { return };
        let c = &self.curves;
        for (i, m) in self.muscles.iter().enumerate() {
            let s = &states[i];
            let (l_n, l0, cos, lts) = (fibres.l[i], m.l_opt, m.cos_penn, m.tendon_slack);
            let (x, a_fl, fpe) = (s.x, s.a * s.fl, c.fpe(s.x));
            let per_speed = 1.0 / (l0 * dt);
            // R(l), increasing in l: fibre force minus tendon force at the new length, and
            // its slope.
            let residual = |l: f64| {
                let v = (l - l_n) * per_speed;
                let lt = (s.l_mt - l * cos) / lts;
                let r = a_fl * c.fv(x, v) + fpe + t.beta * v - t.force(lt) / cos;
                let slope = (a_fl * c.fv_slope(x, v) + t.beta) * per_speed + t.slope(lt) / lts;
                (r, slope)
            };
            // The bracket: at a vanishing length the fibre shortens faster than it can
            // pull (R < 0); once the tendon is slack and the fibre no shorter, R >= 0.
            let tiny = 1e-9 * l0;
            let (mut lo, mut hi) = (tiny, l_n.max(s.l_mt / cos).max(tiny) + tiny);
            let mut l = (l_n + fibres.v[i] * l0 * dt).clamp(lo, hi);
            for _ in 0..40 {
                let (r, slope) = residual(l);
                if r > 0.0 {
                    hi = l;
                } else {
                    lo = l;
                }
                let mut next = l - r / slope;
                if !(next > lo && next < hi) {
                    next = 0.5 * (lo + hi);
                }
                let done = (next - l).abs() <= 1e-12 * l0;
                l = next;
                if done {
                    break;
                }
            }
            fibres.v[i] = (l - l_n) * per_speed;
            fibres.l[i] = l;
        }
    }

    /// Joint-space damping of the muscles, diagonal part: `-d tau_j / d qd_j` (N m s/rad).
    /// Zero where a muscle's force is clamped at zero, and through a compliant tendon.
    pub fn joint_damping(&self, states: &[MuscleState; 7]) -> [f64; 3] {
        let mut c = [0.0; 3];
        for (m, s) in self.muscles.iter().zip(states) {
            if s.f <= 0.0 {
                continue;
            }
            let df_dv = m.fmax * s.a * s.fl * self.curves.fv_slope(s.x, s.v);
            for j in 0..3 {
                // v = -sum_k r_over_l[k] qd_k, tau_j = sum r[j] f
                c[j] += s.r[j] * s.r_over_l[j] * df_dv;
            }
        }
        c
    }

    /// Joint torques (extension positive, N m) from muscle forces.
    pub fn torques(&self, states: &[MuscleState; 7]) -> [f64; 3] {
        let mut tau = [0.0; 3];
        for s in states {
            for j in 0..3 {
                tau[j] += s.r[j] * s.f;
            }
        }
        tau
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ParamSet;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }

    fn spec_set() -> MuscleSet {
        MuscleSet::from_params(&ParamSet::named("spec").unwrap().body)
    }

    #[test]
    fn force_length_hand_values() {
        let c = spec_set().curves;
        close(c.fl(1.0), 1.0, 1e-15);
        // x = 0.8: 0.8^2.3 = 0.59857; (0.40143 / 1.26)^1.62 = 0.156771; exp(-0.156771)
        close(c.fl(0.8), 0.854_899_4, 1e-6);
        assert!(c.fl(1.2) < 1.0 && c.fl(0.6) < c.fl(0.8));
    }

    #[test]
    fn no_active_force_below_the_floor() {
        let mut c = spec_set().curves;
        // The old clamp: a fibre of no length still pulls with half its isometric force.
        close(c.fl(0.0), (-(1.0_f64 / 1.26).powf(1.62)).exp(), 1e-12);
        assert!(c.fl(-0.2) > 0.5);
        c.fl_floor = Some((0.5, 0.25));
        for x in [-0.2, 0.0, 0.3, 0.5] {
            assert_eq!(c.fl(x), 0.0, "x = {x}");
            assert_eq!(
                c.force(1.0, x, 0.0),
                c.fpe(x),
                "only passive force at x = {x}"
            );
        }
        // Halfway up the ramp: smoothstep(0.5) = 0.5 of the BSL value.
        let bsl = (-((0.625_f64.powf(2.3) - 1.0) / 1.26).abs().powf(1.62)).exp();
        close(c.fl(0.625), 0.5 * bsl, 1e-12);
        // Above the ramp the curve is the BSL curve, unchanged.
        close(c.fl(0.8), 0.854_899_4, 1e-6);
        close(c.fl(1.0), 1.0, 1e-15);
        // Continuous and monotonic up the ramp.
        let mut last = 0.0;
        for i in 0..=100 {
            let f = c.fl(0.5 + 0.3 * i as f64 / 100.0);
            assert!(f >= last, "monotonic");
            assert!(f - last < 0.03, "continuous");
            last = f;
        }
    }

    #[test]
    fn compliant_fibres_settle_where_fibre_and_tendon_forces_balance() {
        let set = MuscleSet::from_params(&ParamSet::named("cat-leg").unwrap().body);
        let t = set.tendons.expect("cat-leg has compliant tendons");
        let q = set.neutral;
        let mut fib = set.rest(&q);
        let a = [0.0, 0.3, 0.6, 1.0, 0.5, 0.2, 0.8];
        for _ in 0..8000 {
            let s = set.states(&q, &[0.0; 3], &a, &fib);
            set.advance(&mut fib, &s, 0.25e-3);
        }
        let s = set.states(&q, &[0.0; 3], &a, &fib);
        for (i, m) in set.muscles.iter().enumerate() {
            let c = &set.curves;
            let fibre = m.fmax * (a[i] * c.fl(s[i].x) * c.fv(s[i].x, 0.0) + c.fpe(s[i].x));
            assert!(
                fib.v[i].abs() < 1e-6,
                "muscle {i} still moving: {}",
                fib.v[i]
            );
            assert!(
                (s[i].f - fibre * m.cos_penn).abs() < 1e-6 * m.fmax,
                "muscle {i}: tendon {} vs fibre {}",
                s[i].f,
                fibre * m.cos_penn
            );
            assert!(s[i].x > 0.0);
            // An active muscle stretches its tendon past its slack length.
            let (l_mt, _) = set.path(m, &q);
            if a[i] > 0.0 && s[i].f > 1.0 {
                assert!(l_mt - fib.l[i] * m.cos_penn > m.tendon_slack);
            }
        }
        assert!(t.force(1.0) == 0.0 && t.force(1.049) > 0.9 && t.force(1.049) < 1.2);
        // Past fmax the curve is its own tangent: continuous, linear, no overflow.
        let l1 = t.l_fmax();
        assert!((t.force(l1) - 1.0).abs() < 1e-12);
        assert!((t.force(l1 + 1e-9) - 1.0).abs() < 1e-6);
        assert!((t.slope(l1 - 1e-12) - t.slope(l1 + 1e-12)).abs() < 1e-6);
        assert_eq!(t.force(3.0), 1.0 + 1.25 * t.kt * (3.0 - l1));
    }

    #[test]
    fn force_velocity_hand_values() {
        let c = spec_set().curves;
        close(c.fv(1.0, 0.0), 1.0, 1e-15);
        // shortening at v = -1: (-7.88 + 1) / (-7.88 - 5.88) = 0.5
        close(c.fv(1.0, -1.0), 6.88 / 13.76, 1e-15);
        // lengthening at v = 0.5, x = 1: (0.35 - (-4.70 + 8.41 - 5.34) 0.5) / 0.85
        close(c.fv(1.0, 0.5), (0.35 + 1.63 * 0.5) / 0.85, 1e-12);
        assert_eq!(c.fv(1.0, -8.0), 0.0);
    }

    #[test]
    fn fv_slope_matches_finite_differences() {
        let c = spec_set().curves;
        for &(x, v) in &[
            (1.0, -1.0),
            (0.9, -0.2),
            (1.1, 0.3),
            (1.0, 0.01),
            (0.8, -3.0),
        ] {
            let h = 1e-6;
            let fd = (c.fv(x, v + h) - c.fv(x, v - h)) / (2.0 * h);
            close(c.fv_slope(x, v), fd, 1e-5);
        }
        // at v = 0: (1 + cv0) / -vmax = 6.88 / 7.88 from the shortening side
        close(c.fv_slope(1.0, 0.0), 6.88 / 7.88, 1e-12);
    }

    #[test]
    fn joint_damping_is_the_velocity_derivative_of_torque() {
        let set = spec_set();
        let n = set.neutral;
        let a = [0.5; 7];
        let qd = [0.3, -0.2, 0.1];
        let s = set.states(&n, &qd, &a, &Fibres::default());
        let c = set.joint_damping(&s);
        for j in 0..3 {
            let h = 1e-6;
            let (mut up, mut dn) = (qd, qd);
            up[j] += h;
            dn[j] -= h;
            let tu = set.torques(&set.states(&n, &up, &a, &Fibres::default()))[j];
            let td = set.torques(&set.states(&n, &dn, &a, &Fibres::default()))[j];
            close(c[j], -(tu - td) / (2.0 * h), 1e-5);
            assert!(c[j] > 0.0);
        }
    }

    #[test]
    fn passive_force_hand_values() {
        let c = spec_set().curves;
        // x = 1.2 (= xmax): z = (1 - 1.17) / 0.046 = -3.69565; 23 * 0.046 * ln(1 + e^z)
        let z: f64 = (1.0 - 1.17) / 0.046;
        close(c.fpe(1.2), 23.0 * 0.046 * z.exp().ln_1p(), 1e-15);
        close(c.fpe(1.2), 0.025_950_6, 1e-6);
        assert!(c.fpe(0.85) < 1e-4);
        assert!(c.fpe(1e6).is_finite());
    }

    #[test]
    fn geometry_and_torque_hand_values() {
        let set = spec_set();
        let n = set.neutral;
        // IP (hip flexor, r 0.010, L 0.040): hip extended by 0.1 rad lengthens it by 0.025.
        let q = [n[0] + 0.1, n[1], n[2]];
        let s = set.states(&q, &[0.0; 3], &[0.0; 7], &Fibres::default());
        close(s[0].x, 0.85 + 0.025, 1e-12);
        // AB (hip extensor, r 0.020, L 0.060) shortens by 0.1 * 0.02 / 0.06
        close(s[1].x, 0.85 - 0.1 / 3.0, 1e-12);
        // PB spans hip (extends) and knee (flexes): knee extension lengthens it.
        let s = set.states(
            &[n[0], n[1] + 0.2, n[2]],
            &[0.0, 1.0, 0.0],
            &[0.0; 7],
            &Fibres::default(),
        );
        close(s[2].x, 0.85 + 0.2 * 0.015 / 0.070, 1e-12);
        close(s[2].v, 0.015 / 0.070, 1e-12);
        // Fully active VL at neutral: f = 160 * FL(0.85) * 1 + passive; knee torque r f.
        let mut a = [0.0; 7];
        a[3] = 1.0;
        let s = set.states(&n, &[0.0; 3], &a, &Fibres::default());
        let c = set.curves;
        close(s[3].f, 160.0 * (c.fl(0.85) + c.fpe(0.85)), 1e-9);
        let tau = set.torques(&s);
        // Only passive forces elsewhere: knee torque is VL's 0.010 f minus tiny passive terms.
        close(tau[1], 0.010 * s[3].f, 1e-3);
        assert!(tau[1] > 0.0, "VL extends the knee");
    }
}
