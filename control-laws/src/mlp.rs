//! A small fixed-size multilayer perceptron for the neural laws (section 3).
//!
//! y = W2 tanh(W1 (s ∘ x) + b1) + b2: one tanh hidden layer, a linear output
//! layer, fixed per-input scale factors s. Every array is a const-generic nalgebra
//! matrix, so the forward pass, the backpropagation and the weight update never
//! allocate. Training follows eq 35: for a given output-side signal g (u of eq 30
//! pushed through ∂φ/∂y), Δw(t) = η (∂yᵀ/∂w) g + α Δw(t−1), w += Δw.
//!
//! The divergence guard ([`Mlp::check`]) reports non-finite weights or a weight
//! norm above a bound; the laws turn that into `LawError::Diverged`.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::LawError;

/// splitmix64: a tiny deterministic PRNG (Steele, Lea, Flood 2014) for the seeded
/// initialisation. Not for anything that needs statistical quality.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [−1, 1).
    pub fn uniform_pm1(&mut self) -> f64 {
        // 53 random bits → [0, 1)
        let u = (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        2.0 * u - 1.0
    }
}

/// Everything one forward pass computed that the backward pass needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pass<const I: usize, const H: usize, const O: usize> {
    /// Scaled input s ∘ x.
    pub s: SVector<f64, I>,
    /// Hidden activations tanh(W1 s + b1).
    pub h: SVector<f64, H>,
    /// Output.
    pub y: SVector<f64, O>,
}

impl<const I: usize, const H: usize, const O: usize> Default for Pass<I, H, O> {
    fn default() -> Self {
        Self {
            s: SVector::zeros(),
            h: SVector::zeros(),
            y: SVector::zeros(),
        }
    }
}

/// The weights and their last increments (the momentum term of eq 35).
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp<const I: usize, const H: usize, const O: usize> {
    pub w1: SMatrix<f64, H, I>,
    pub b1: SVector<f64, H>,
    pub w2: SMatrix<f64, O, H>,
    pub b2: SVector<f64, O>,
    dw1: SMatrix<f64, H, I>,
    db1: SVector<f64, H>,
    dw2: SMatrix<f64, O, H>,
    db2: SVector<f64, O>,
    /// Fixed per-input scale factors s.
    pub in_scale: SVector<f64, I>,
}

/// Why a set of weights does not fit a network ([`Mlp::set_weights`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WeightsError {
    /// The weights are for a network of another shape.
    #[error("weights are for a {}-{}-{} network, this law's is {}-{}-{}", .got[0], .got[1], .got[2], .want[0], .want[1], .want[2])]
    Shape { got: [usize; 3], want: [usize; 3] },
    /// The shape is right but a matrix has the wrong number of entries.
    #[error("weights field {field} has {got} numbers, a {}-{}-{} network needs {want}", .shape[0], .shape[1], .shape[2])]
    Length {
        field: &'static str,
        got: usize,
        want: usize,
        shape: [usize; 3],
    },
    /// A weight is NaN or infinite.
    #[error("weights contain a non-finite number")]
    NonFinite,
}

/// The weights as plain numbers, for saving and loading (off the control thread).
/// Matrices are row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpWeights {
    pub inputs: usize,
    pub hidden: usize,
    pub outputs: usize,
    pub w1: Vec<f64>,
    pub b1: Vec<f64>,
    pub w2: Vec<f64>,
    pub b2: Vec<f64>,
}

impl<const I: usize, const H: usize, const O: usize> Mlp<I, H, O> {
    /// Seeded initialisation: W1, b1 uniform in ±`init_scale`/√I (so a hidden
    /// unit's pre-activation has about the spread `init_scale` for unit-range
    /// scaled inputs); W2, b2 start at zero so the network's output is zero and
    /// the law starts as its network-free base law (no kick, no random torque).
    pub fn new(seed: u64, init_scale: f64, in_scale: SVector<f64, I>) -> Self {
        let mut rng = SplitMix64::new(seed);
        let a = init_scale / (I as f64).sqrt();
        let w1 = SMatrix::<f64, H, I>::from_fn(|_, _| a * rng.uniform_pm1());
        let b1 = SVector::<f64, H>::from_fn(|_, _| a * rng.uniform_pm1());
        Self {
            w1,
            b1,
            w2: SMatrix::zeros(),
            b2: SVector::zeros(),
            dw1: SMatrix::zeros(),
            db1: SVector::zeros(),
            dw2: SMatrix::zeros(),
            db2: SVector::zeros(),
            in_scale,
        }
    }

    /// Forward pass.
    #[inline]
    pub fn forward(&self, x: &SVector<f64, I>) -> Pass<I, H, O> {
        let s = self.in_scale.component_mul(x);
        let mut h = self.w1 * s + self.b1;
        h.apply(|v| *v = v.tanh());
        let y = self.w2 * h + self.b2;
        Pass { s, h, y }
    }

    /// Gradient of gᵀ y with respect to every weight, at the pass `p` (that is,
    /// (∂yᵀ/∂w) g): returned as (dW1, db1, dW2, db2).
    #[inline]
    #[allow(clippy::type_complexity)]
    pub fn backprop(
        &self,
        p: &Pass<I, H, O>,
        g: &SVector<f64, O>,
    ) -> (
        SMatrix<f64, H, I>,
        SVector<f64, H>,
        SMatrix<f64, O, H>,
        SVector<f64, O>,
    ) {
        let gw2 = g * p.h.transpose();
        let gb2 = *g;
        // back through W2 and tanh' = 1 − h²
        let mut gh = self.w2.transpose() * g;
        for k in 0..H {
            gh[k] *= 1.0 - p.h[k] * p.h[k];
        }
        let gw1 = gh * p.s.transpose();
        (gw1, gh, gw2, gb2)
    }

    /// Eq 35: Δw(t) = η (∂yᵀ/∂w) g + α Δw(t−1), then w += Δw. `g` is the
    /// output-side training signal (u for φ = y). `eta_out_bias` multiplies η for
    /// the output biases b2 only (1 = plain eq 35).
    #[inline]
    pub fn train(
        &mut self,
        p: &Pass<I, H, O>,
        g: &SVector<f64, O>,
        eta: f64,
        alpha: f64,
        eta_out_bias: f64,
    ) {
        let (gw1, gb1, gw2, gb2) = self.backprop(p, g);
        self.dw1 = gw1 * eta + self.dw1 * alpha;
        self.db1 = gb1 * eta + self.db1 * alpha;
        self.dw2 = gw2 * eta + self.dw2 * alpha;
        self.db2 = gb2 * (eta * eta_out_bias) + self.db2 * alpha;
        self.w1 += self.dw1;
        self.b1 += self.db1;
        self.w2 += self.dw2;
        self.b2 += self.db2;
    }

    /// Forgets the momentum (on activation: the previous increments belong to
    /// another episode).
    pub fn clear_momentum(&mut self) {
        self.dw1.fill(0.0);
        self.db1.fill(0.0);
        self.dw2.fill(0.0);
        self.db2.fill(0.0);
    }

    /// Projection onto the ball ‖w‖ ≤ `r` (all weights and biases as one
    /// vector): scales them by r/‖w‖ when outside. The Euclidean projection onto
    /// a closed convex set containing the ideal weights never moves the
    /// estimate away from them, so it cannot raise V = ½‖w − w*‖²
    /// (docs/controllers.md). The momentum terms are left alone: they are
    /// bounded by η‖g‖/(1 − α) and the next projection catches them. Returns
    /// whether it acted. No allocation.
    #[inline]
    pub fn project_ball(&mut self, r: f64) -> bool {
        let n = self.weight_norm();
        if n.is_finite() && n > r {
            let f = r / n;
            self.w1 *= f;
            self.b1 *= f;
            self.w2 *= f;
            self.b2 *= f;
            true
        } else {
            false
        }
    }

    /// Multiplies every weight and bias by `f` (the leakage step). No allocation.
    #[inline]
    pub fn scale(&mut self, f: f64) {
        self.w1 *= f;
        self.b1 *= f;
        self.w2 *= f;
        self.b2 *= f;
    }

    /// Euclidean norm of all weights and biases together.
    pub fn weight_norm(&self) -> f64 {
        (self.w1.norm_squared()
            + self.b1.norm_squared()
            + self.w2.norm_squared()
            + self.b2.norm_squared())
        .sqrt()
    }

    /// The divergence guard: `Err(Diverged)` if any weight is not finite or the
    /// weight norm exceeds `bound`. (A NaN norm fails the `<=` test too.)
    #[inline]
    pub fn check(&self, bound: f64) -> Result<(), LawError> {
        let n = self.weight_norm();
        if n.is_finite() && n <= bound {
            Ok(())
        } else {
            Err(LawError::Diverged)
        }
    }

    /// Appends W1, b1, W2, b2 (nalgebra's column-major order) to `out` at `*n`.
    /// No allocation: used for the daemon's state hand-over.
    pub fn write_flat(&self, out: &mut [f64], n: &mut usize) {
        use crate::state_io::put;
        put(out, n, self.w1.as_slice());
        put(out, n, self.b1.as_slice());
        put(out, n, self.w2.as_slice());
        put(out, n, self.b2.as_slice());
    }

    /// Reads what [`Self::write_flat`] wrote; on error nothing is changed.
    pub fn read_flat(&mut self, v: &[f64], n: &mut usize) -> Result<(), LawError> {
        use crate::state_io::take;
        let mut copy = self.clone();
        take(v, n, copy.w1.as_mut_slice())?;
        take(v, n, copy.b1.as_mut_slice())?;
        take(v, n, copy.w2.as_mut_slice())?;
        take(v, n, copy.b2.as_mut_slice())?;
        copy.clear_momentum();
        *self = copy;
        Ok(())
    }

    /// The weights as a law's whole learned state (see `Controller::write_state`).
    pub fn write_state(&self, out: &mut [f64]) -> usize {
        let mut n = 0;
        self.write_flat(out, &mut n);
        n
    }

    /// Loads a whole learned state written by [`Self::write_state`]; on error
    /// nothing changes.
    pub fn read_state(&mut self, v: &[f64]) -> Result<(), LawError> {
        let mut n = 0;
        let mut net = self.clone();
        net.read_flat(v, &mut n)?;
        crate::state_io::done(v, n)?;
        *self = net;
        Ok(())
    }

    /// The weights as plain numbers (allocates: not for the control thread).
    pub fn weights(&self) -> MlpWeights {
        let row_major = |m: &[f64], rows: usize, cols: usize| -> Vec<f64> {
            // nalgebra is column-major
            let mut v = Vec::with_capacity(rows * cols);
            for r in 0..rows {
                for c in 0..cols {
                    v.push(m[c * rows + r]);
                }
            }
            v
        };
        MlpWeights {
            inputs: I,
            hidden: H,
            outputs: O,
            w1: row_major(self.w1.as_slice(), H, I),
            b1: self.b1.as_slice().to_vec(),
            w2: row_major(self.w2.as_slice(), O, H),
            b2: self.b2.as_slice().to_vec(),
        }
    }

    /// Loads weights saved by [`Self::weights`]; the sizes must match.
    pub fn set_weights(&mut self, w: &MlpWeights) -> Result<(), WeightsError> {
        let shape = [I, H, O];
        if [w.inputs, w.hidden, w.outputs] != shape {
            return Err(WeightsError::Shape {
                got: [w.inputs, w.hidden, w.outputs],
                want: shape,
            });
        }
        for (field, got, want) in [
            ("w1", w.w1.len(), H * I),
            ("b1", w.b1.len(), H),
            ("w2", w.w2.len(), O * H),
            ("b2", w.b2.len(), O),
        ] {
            if got != want {
                return Err(WeightsError::Length {
                    field,
                    got,
                    want,
                    shape,
                });
            }
        }
        if !w
            .w1
            .iter()
            .chain(&w.b1)
            .chain(&w.w2)
            .chain(&w.b2)
            .all(|x| x.is_finite())
        {
            return Err(WeightsError::NonFinite);
        }
        self.w1 = SMatrix::from_row_slice(&w.w1);
        self.b1 = SVector::from_column_slice(&w.b1);
        self.w2 = SMatrix::from_row_slice(&w.w2);
        self.b2 = SVector::from_column_slice(&w.b2);
        self.clear_momentum();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net() -> Mlp<3, 4, 2> {
        let mut m = Mlp::<3, 4, 2>::new(7, 1.5, SVector::from([1.0, 0.5, 2.0]));
        // non-zero output layer so the hidden gradients are exercised
        let mut r = SplitMix64::new(99);
        m.w2 = SMatrix::from_fn(|_, _| r.uniform_pm1());
        m.b2 = SVector::from_fn(|_, _| r.uniform_pm1());
        m
    }

    #[test]
    fn backprop_matches_finite_differences_of_every_weight() {
        let m = net();
        let x = SVector::from([0.3, -0.7, 0.2]);
        let g = SVector::from([0.8, -1.3]);
        let p = m.forward(&x);
        let (gw1, gb1, gw2, gb2) = m.backprop(&p, &g);
        let f = |m: &Mlp<3, 4, 2>| g.dot(&m.forward(&x).y);
        let eps = 1e-6;
        let check = |an: f64, plus: Mlp<3, 4, 2>, minus: Mlp<3, 4, 2>| {
            let fd = (f(&plus) - f(&minus)) / (2.0 * eps);
            assert!(
                (an - fd).abs() < 1e-8 * (1.0 + fd.abs()),
                "analytic {an} vs fd {fd}"
            );
        };
        for r in 0..4 {
            for c in 0..3 {
                let (mut a, mut b) = (m.clone(), m.clone());
                a.w1[(r, c)] += eps;
                b.w1[(r, c)] -= eps;
                check(gw1[(r, c)], a, b);
            }
            let (mut a, mut b) = (m.clone(), m.clone());
            a.b1[r] += eps;
            b.b1[r] -= eps;
            check(gb1[r], a, b);
        }
        for r in 0..2 {
            for c in 0..4 {
                let (mut a, mut b) = (m.clone(), m.clone());
                a.w2[(r, c)] += eps;
                b.w2[(r, c)] -= eps;
                check(gw2[(r, c)], a, b);
            }
            let (mut a, mut b) = (m.clone(), m.clone());
            a.b2[r] += eps;
            b.b2[r] -= eps;
            check(gb2[r], a, b);
        }
    }

    #[test]
    fn momentum_update_follows_eq_35() {
        let mut m = net();
        let x = SVector::from([0.1, 0.2, -0.3]);
        let g = SVector::from([0.5, 0.25]);
        let (eta, alpha) = (0.1, 0.6);
        let p = m.forward(&x);
        let (_, _, gw2a, gb2a) = m.backprop(&p, &g);
        let w2_0 = m.w2;
        let b2_0 = m.b2;
        m.train(&p, &g, eta, alpha, 1.0);
        // first step: Δw = η ∂yᵀ/∂w g (no previous increment)
        assert!((m.w2 - (w2_0 + gw2a * eta)).norm() < 1e-15);
        let d1 = gw2a * eta;
        let p2 = m.forward(&x);
        let (_, _, gw2b, gb2b) = m.backprop(&p2, &g);
        let w2_1 = m.w2;
        m.train(&p2, &g, eta, alpha, 1.0);
        // second step: Δw(t) = η ∂yᵀ/∂w g + α Δw(t−1)
        assert!((m.w2 - (w2_1 + gw2b * eta + d1 * alpha)).norm() < 1e-14);
        // the output-bias multiplier scales η for b2 only
        let b2_1 = b2_0 + gb2a * eta;
        let mut m3 = m.clone();
        let p3 = m3.forward(&x);
        let (_, _, _, gb2c) = m3.backprop(&p3, &g);
        let b2_2 = m3.b2;
        m3.clear_momentum();
        m3.train(&p3, &g, eta, alpha, 4.0);
        assert!((m3.b2 - (b2_2 + gb2c * (4.0 * eta))).norm() < 1e-14);
        let _ = (b2_1, gb2b);
    }

    #[test]
    fn divergence_guard_trips_on_large_or_non_finite_weights() {
        let mut m = net();
        let n = m.weight_norm();
        assert!(m.check(n * 1.01).is_ok());
        assert_eq!(m.check(n * 0.99), Err(LawError::Diverged));
        m.w1[(0, 0)] = f64::NAN;
        assert_eq!(m.check(1e300), Err(LawError::Diverged));
        let mut m = net();
        m.b2[1] = f64::INFINITY;
        assert_eq!(m.check(1e300), Err(LawError::Diverged));
    }

    #[test]
    fn weights_round_trip_and_size_mismatch_is_refused() {
        let m = net();
        let w = m.weights();
        let mut m2 = Mlp::<3, 4, 2>::new(1, 0.1, m.in_scale);
        m2.set_weights(&w).unwrap();
        assert_eq!((m2.w1, m2.b1, m2.w2, m2.b2), (m.w1, m.b1, m.w2, m.b2));
        let mut m3 = Mlp::<3, 5, 2>::new(1, 0.1, m.in_scale);
        let e = m3.set_weights(&w).unwrap_err();
        assert_eq!(
            e,
            WeightsError::Shape {
                got: [3, 4, 2],
                want: [3, 5, 2]
            }
        );
        assert_eq!(
            e.to_string(),
            "weights are for a 3-4-2 network, this law's is 3-5-2"
        );
        // right shape, a matrix short of numbers
        let mut short = w.clone();
        short.w2.pop();
        let e = m2.set_weights(&short).unwrap_err();
        assert!(
            matches!(
                e,
                WeightsError::Length {
                    field: "w2",
                    got: 7,
                    want: 8,
                    ..
                }
            ),
            "{e}"
        );
        let mut nan = w.clone();
        nan.b1[0] = f64::NAN;
        assert_eq!(m2.set_weights(&nan), Err(WeightsError::NonFinite));
    }

    #[test]
    fn initialisation_is_deterministic_in_the_seed() {
        let s = SVector::from([1.0, 1.0, 1.0]);
        assert_eq!(
            Mlp::<3, 4, 2>::new(5, 1.0, s),
            Mlp::<3, 4, 2>::new(5, 1.0, s)
        );
        assert_ne!(
            Mlp::<3, 4, 2>::new(5, 1.0, s).w1,
            Mlp::<3, 4, 2>::new(6, 1.0, s).w1
        );
    }
}
