//! CMA-ES (Hansen, "The CMA Evolution Strategy: A Tutorial", 2016) on nalgebra: the
//! (mu/mu_w, lambda) strategy with cumulative step-size adaptation and rank-one plus
//! rank-mu covariance updates, with the tutorial's default constants.
//!
//! Deterministic: generation g samples from a ChaCha stream derived from (seed, g) alone,
//! so the state needs no random-generator state and a search resumed from a checkpoint
//! draws the same candidates as an uninterrupted one.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The strategy's constants, fixed by the dimension (tutorial, Table 1).
#[derive(Debug, Clone)]
pub struct Constants {
    pub n: usize,
    pub lambda: usize,
    pub mu: usize,
    pub weights: Vec<f64>,
    pub mueff: f64,
    pub c_sigma: f64,
    pub d_sigma: f64,
    pub c_c: f64,
    pub c1: f64,
    pub c_mu: f64,
    /// E||N(0, I)||.
    pub chi_n: f64,
}

impl Constants {
    pub fn new(n: usize, lambda: Option<usize>) -> Self {
        let nf = n as f64;
        let lambda = lambda
            .unwrap_or(4 + (3.0 * nf.ln()).floor() as usize)
            .max(2);
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mueff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mueff + 2.0) / (nf + mueff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let c1 = 2.0 / ((nf + 1.3).powi(2) + mueff);
        let c_mu = (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((nf + 2.0).powi(2) + mueff));
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        Self {
            n,
            lambda,
            mu,
            weights,
            mueff,
            c_sigma,
            d_sigma,
            c_c,
            c1,
            c_mu,
            chi_n,
        }
    }
}

/// The full state of a search: everything a checkpoint must hold. Numbers are stored as
/// their shortest round-trip decimal strings (see [`exact`]) so a checkpoint read back is
/// bit-identical.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct State {
    pub seed: u64,
    pub lambda: usize,
    /// Completed generations.
    pub generation: u64,
    #[serde(with = "exact::vec")]
    pub mean: Vec<f64>,
    #[serde(with = "exact::one")]
    pub sigma: f64,
    /// Covariance, row-major n x n.
    #[serde(with = "exact::vec")]
    pub cov: Vec<f64>,
    #[serde(with = "exact::vec")]
    pub p_sigma: Vec<f64>,
    #[serde(with = "exact::vec")]
    pub p_c: Vec<f64>,
}

/// A state with its eigendecomposition, ready to sample.
pub struct Cmaes {
    pub state: State,
    pub k: Constants,
    b: DMatrix<f64>,
    d: DVector<f64>,
}

impl Cmaes {
    pub fn new(x0: &[f64], sigma0: f64, lambda: Option<usize>, seed: u64) -> Self {
        let n = x0.len();
        let k = Constants::new(n, lambda);
        let state = State {
            seed,
            lambda: k.lambda,
            generation: 0,
            mean: x0.to_vec(),
            sigma: sigma0,
            cov: DMatrix::<f64>::identity(n, n).as_slice().to_vec(),
            p_sigma: vec![0.0; n],
            p_c: vec![0.0; n],
        };
        Self::from_state(state)
    }

    /// Rebuild from a checkpointed state (the decomposition is a function of the covariance).
    pub fn from_state(state: State) -> Self {
        let n = state.mean.len();
        let k = Constants::new(n, Some(state.lambda));
        let (b, d) = decompose(&DMatrix::from_row_slice(n, n, &state.cov));
        Self { state, k, b, d }
    }

    /// The random stream of generation g: a function of (seed, g) only.
    fn rng(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.state.seed);
        rng.set_stream(self.state.generation);
        rng
    }

    /// This generation's lambda candidates (deterministic).
    pub fn ask(&self) -> Vec<Vec<f64>> {
        let n = self.k.n;
        let mut rng = self.rng();
        let m = DVector::from_column_slice(&self.state.mean);
        (0..self.k.lambda)
            .map(|_| {
                let z = DVector::from_fn(n, |_, _| gauss(&mut rng));
                let y = &self.b * z.component_mul(&self.d);
                (&m + self.state.sigma * y).as_slice().to_vec()
            })
            .collect()
    }

    /// Update from the candidates of [`Cmaes::ask`] and their objective values (lower is
    /// better; ties keep the candidates' order).
    pub fn tell(&mut self, xs: &[Vec<f64>], fs: &[f64]) {
        let (n, k) = (self.k.n, &self.k);
        let s = &mut self.state;
        let mut order: Vec<usize> = (0..xs.len()).collect();
        order.sort_by(|&a, &b| fs[a].total_cmp(&fs[b]));
        let m_old = DVector::from_column_slice(&s.mean);
        let ys: Vec<DVector<f64>> = order[..k.mu]
            .iter()
            .map(|&i| (DVector::from_column_slice(&xs[i]) - &m_old) / s.sigma)
            .collect();
        let mut y_w = DVector::zeros(n);
        for (w, y) in k.weights.iter().zip(&ys) {
            y_w += *w * y;
        }
        let m = &m_old + s.sigma * &y_w;
        // C^(-1/2) y_w = B D^-1 B^T y_w.
        let inv_sqrt_y = &self.b * (self.b.transpose() * &y_w).component_div(&self.d);
        let p_sigma = (1.0 - k.c_sigma) * DVector::from_column_slice(&s.p_sigma)
            + (k.c_sigma * (2.0 - k.c_sigma) * k.mueff).sqrt() * inv_sqrt_y;
        let g = (s.generation + 1) as f64;
        let ps_norm = p_sigma.norm();
        let h_sigma = ps_norm / (1.0 - (1.0 - k.c_sigma).powf(2.0 * g)).sqrt()
            < (1.4 + 2.0 / (n as f64 + 1.0)) * k.chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        let p_c = (1.0 - k.c_c) * DVector::from_column_slice(&s.p_c)
            + h * (k.c_c * (2.0 - k.c_c) * k.mueff).sqrt() * &y_w;
        let c_old = DMatrix::from_row_slice(n, n, &s.cov);
        let mut c = (1.0 - k.c1 - k.c_mu + (1.0 - h) * k.c1 * k.c_c * (2.0 - k.c_c)) * c_old
            + k.c1 * &p_c * p_c.transpose();
        for (w, y) in k.weights.iter().zip(&ys) {
            c += k.c_mu * *w * y * y.transpose();
        }
        // Keep it exactly symmetric despite rounding.
        let c = 0.5 * (&c + c.transpose());
        s.sigma *= ((k.c_sigma / k.d_sigma) * (ps_norm / k.chi_n - 1.0)).exp();
        s.mean = m.as_slice().to_vec();
        s.p_sigma = p_sigma.as_slice().to_vec();
        s.p_c = p_c.as_slice().to_vec();
        s.cov = c.transpose().as_slice().to_vec();
        s.generation += 1;
        (self.b, self.d) = decompose(&c);
    }
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// B and D (standard deviations along the eigenvectors) of a covariance; eigenvalues are
/// floored so that rounding never makes the matrix indefinite.
fn decompose(c: &DMatrix<f64>) -> (DMatrix<f64>, DVector<f64>) {
    let e = SymmetricEigen::new(c.clone());
    let d = e.eigenvalues.map(|l| l.max(1e-300).sqrt());
    (e.eigenvectors, d)
}

/// Serde helpers writing f64 as the shortest decimal string that reads back to the same
/// bits (Rust's `{:?}` and `str::parse` are exact; serde_json's default float parser is
/// not guaranteed to be).
pub mod exact {
    use serde::{Deserialize, Deserializer, Serializer};

    fn parse<E: serde::de::Error>(s: &str) -> Result<f64, E> {
        s.parse()
            .map_err(|_| E::custom(format!("not a number: {s}")))
    }

    pub mod one {
        use super::*;
        pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
            s.serialize_str(&format!("{x:?}"))
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
            parse(&String::deserialize(d)?)
        }
    }

    pub mod vec {
        use super::*;
        pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
            s.collect_seq(v.iter().map(|x| format!("{x:?}")))
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
            Vec::<String>::deserialize(d)?
                .iter()
                .map(|s| parse(s))
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Run until f < tol or the budget is spent; returns (best f, evaluations).
    fn minimize(
        f: impl Fn(&[f64]) -> f64,
        x0: &[f64],
        sigma0: f64,
        seed: u64,
        tol: f64,
        budget: usize,
    ) -> (f64, usize) {
        let mut es = Cmaes::new(x0, sigma0, None, seed);
        let (mut best, mut evals) = (f64::INFINITY, 0);
        while evals < budget && best >= tol {
            let xs = es.ask();
            let fs: Vec<f64> = xs.iter().map(|x| f(x)).collect();
            evals += xs.len();
            best = fs.iter().copied().fold(best, f64::min);
            es.tell(&xs, &fs);
        }
        (best, evals)
    }

    fn sphere(x: &[f64]) -> f64 {
        x.iter().map(|v| v * v).sum()
    }

    fn rosenbrock(x: &[f64]) -> f64 {
        x.windows(2)
            .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
            .sum()
    }

    /// An ellipsoid of condition 1e6 in coordinates rotated by a fixed random orthogonal
    /// matrix, so the axes are not the coordinate axes.
    fn rotated_ellipsoid(n: usize) -> impl Fn(&[f64]) -> f64 {
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let a: DMatrix<f64> = DMatrix::from_fn(n, n, |_, _| gauss(&mut rng));
        let q = a.qr().q();
        move |x: &[f64]| {
            let y: DVector<f64> = &q * DVector::from_column_slice(x);
            y.iter()
                .enumerate()
                .map(|(i, v)| 1e6f64.powf(i as f64 / (n - 1) as f64) * v * v)
                .sum()
        }
    }

    #[test]
    fn constants_follow_the_tutorial() {
        let k = Constants::new(10, None);
        assert_eq!((k.lambda, k.mu), (10, 5));
        assert!((k.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(k.weights.windows(2).all(|w| w[0] > w[1]));
        assert!((3.0..4.0).contains(&k.mueff), "{}", k.mueff);
        assert!(k.c1 + k.c_mu <= 1.0);
        assert_eq!(Constants::new(39, None).lambda, 14);
    }

    #[test]
    fn finds_the_sphere_minimum() {
        let (f, evals) = minimize(sphere, &[3.0; 10], 1.0, 1, 1e-10, 20_000);
        assert!(f < 1e-10, "f {f} after {evals}");
        assert!(evals < 3000, "{evals} evaluations");
    }

    #[test]
    fn finds_the_rosenbrock_minimum() {
        let (f, evals) = minimize(rosenbrock, &[0.0; 5], 0.5, 3, 1e-6, 20_000);
        assert!(f < 1e-6, "f {f} after {evals}");
    }

    #[test]
    fn learns_a_rotated_ill_conditioned_ellipsoid() {
        let f = rotated_ellipsoid(8);
        let (best, evals) = minimize(&f, &[1.0; 8], 1.0, 5, 1e-8, 30_000);
        assert!(best < 1e-8, "f {best} after {evals}");
    }

    #[test]
    fn same_seed_same_search_and_the_state_round_trips_exactly() {
        let run = |seed: u64, gens: usize| {
            let mut es = Cmaes::new(&[0.3; 6], 0.7, None, seed);
            for _ in 0..gens {
                let xs = es.ask();
                let fs: Vec<f64> = xs.iter().map(|x| rosenbrock(x)).collect();
                es.tell(&xs, &fs);
            }
            es
        };
        assert_eq!(run(7, 20).state, run(7, 20).state);
        assert_ne!(run(7, 20).state, run(8, 20).state);
        // Ten generations, through JSON, ten more: the same as twenty straight.
        let half = run(7, 10);
        let text = serde_json::to_string(&half.state).unwrap();
        let mut es = Cmaes::from_state(serde_json::from_str(&text).unwrap());
        assert_eq!(es.state, half.state);
        for _ in 0..10 {
            let xs = es.ask();
            let fs: Vec<f64> = xs.iter().map(|x| rosenbrock(x)).collect();
            es.tell(&xs, &fs);
        }
        let straight = run(7, 20).state;
        assert_eq!(es.state, straight);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&es.state.cov), bits(&straight.cov));
    }

    #[test]
    fn exact_numbers_survive_json() {
        let xs = [0.1 + 0.2, 1e-300, -2.5e17, std::f64::consts::PI, 5e-324];
        let state = State {
            seed: 1,
            lambda: 4,
            generation: 0,
            mean: xs.to_vec(),
            sigma: 1.0 / 3.0,
            cov: vec![],
            p_sigma: vec![],
            p_c: vec![],
        };
        let back: State = serde_json::from_str(&serde_json::to_string(&state).unwrap()).unwrap();
        for (a, b) in back.mean.iter().zip(&xs) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(back.sigma.to_bits(), (1.0f64 / 3.0).to_bits());
    }
}
