//! Square-root unscented Kalman filter for the network weights: the paper's future work (its
//! Section 4 names the UKF), in van der Merwe & Wan's (2001) square-root form for parameter
//! estimation, with the same 3-dimensional measurement as the EKF (eqs 28, 32).
//!
//! State: the weights ẑ and a lower-triangular S with P = SSᵀ. Each update uses 2a+1 sigma points
//! χ_0 = ẑ, χ_j± = ẑ ± γ S_j (S_j the j-th column of S), γ = √(a + λ), λ = α²(a + κ) − a, and the
//! measurements Y_i = h(χ_i). Written with d_j± = Y_j± − Y_0 and W = 1/(2γ²) (the weight of every
//! sigma point but the first), the unscented transform's sums become
//! - mean  ŷ = Y_0 + δ,  δ = W Σ_j (d_j+ + d_j−)  (the weights sum to 1);
//! - P_yy = W Σ_j (d_j+ d_j+ᵀ + d_j− d_j−ᵀ) + (β − α²) δδᵀ + R  (the first point's large negative
//!   weight cancels out exactly, so nothing is subtracted from a large number);
//! - P_zy = S B,  B_j = (d_j+ − d_j−) / (2γ).
//!
//! Then with P_yy = L_y L_yᵀ (its square root S_y), V = B L_y⁻ᵀ and U = S V, the gain
//! K = P_zy P_yy⁻¹ acts as K i = U (L_y⁻¹ i), and the covariance update P − K P_yy Kᵀ is
//! S ← cholupdate(S, U, −1), three rank-1 downdates. None of that depends on the measurement: it
//! is all computed in [`WeightUkf::prepare`], which the controller runs after its command has gone
//! out. What is left for the critical path, [`WeightUkf::update`], is a 3×3 solve and ẑ += U y.
//! The downdate itself is applied at the start of the next `prepare` (an update skipped for a
//! non-finite innovation then leaves S as it was).
//!
//! `innovation_about_sigma_mean = false` takes the innovation about Y_0 = h(ẑ), the plain
//! prediction the certainty-equivalence law acts on, instead of ŷ, with P_yy the sigma points'
//! second moment about Y_0 (W Σ_j d dᵀ + R): robust from t = 0 where the textbook ŷ is far from Y_0.
//!
//! Process noise Q = q·I (z_{k+1} = z_k + noise) uses van der Merwe & Wan's time update for
//! parameter estimation, S ← S + D with D = −diag(S) + √(diag(S)² + q): diag(P) grows by exactly
//! q, and S stays triangular with a positive diagonal (an exact P + qI would need an O(a³)
//! factorisation every tick).

use nalgebra::{Matrix3, Vector3};

use crate::config::UkfConfig;
use crate::paper::ekf::{EkfFault, check_checkpoint};
use crate::paper::networks::ERROR_DIM;

/// The measurement model h at the sigma points. [`WeightUkf::prepare`] evaluates it at the centre
/// ẑ first, then at each point χ_j± = ẑ ± γ S_j, which equals ẑ before index j (S is lower
/// triangular), so a model that keeps what it computed at the centre can skip what depends on
/// those weights alone. Any `FnMut(&[f64]) -> Vector3<f64>` is a model that keeps nothing.
pub trait SigmaModel {
    /// h(ẑ).
    fn at_centre(&mut self, centre: &[f64]) -> Vector3<f64>;
    /// h(χ) at a point that equals the last centre at every index before `from`.
    fn at_point(&mut self, point: &[f64], from: usize) -> Vector3<f64>;
}

impl<F: FnMut(&[f64]) -> Vector3<f64>> SigmaModel for F {
    fn at_centre(&mut self, centre: &[f64]) -> Vector3<f64> {
        self(centre)
    }

    fn at_point(&mut self, point: &[f64], _from: usize) -> Vector3<f64> {
        self(point)
    }
}

#[derive(Debug, Clone)]
pub struct WeightUkf {
    a: usize,
    tuning: UkfConfig,
    gamma: f64,
    r: Matrix3<f64>,
    z: Vec<f64>,
    /// S, column-major a×a, lower triangular: column j holds rows j..a at `j * a + j ..`.
    s: Vec<f64>,
    /// U = S V of the prepared update, row-major 3×a; its UUᵀ is what the update takes from P.
    gain_root: Vec<f64>,
    /// B of the prepared update, row-major a×3, then V = B L_y⁻ᵀ in place.
    cross: Vec<f64>,
    /// One sigma point, and the three work vectors of the downdate.
    sigma: Vec<f64>,
    work: Vec<f64>,
    /// L_y, the square root of P_yy, and δ = ŷ − Y_0 of the prepared update.
    l_y: Matrix3<f64>,
    mean_offset: Vector3<f64>,
    /// Σ S_ij² as it stands (trace of P before a pending downdate).
    trace_stored: f64,
    /// Σ U_ij² of the pending downdate.
    trace_pending: f64,
    downdate_pending: bool,
    prepared: bool,
    /// A fault found while preparing, reported by the next update.
    fault: Option<EkfFault>,
    /// Ticks passed without a prepare since the last one (a gap): the next time update adds
    /// their Q too.
    missed_ticks: u64,
}

impl WeightUkf {
    /// Filter with initial weights `z0` and the scenario's tuning (`controller.ukf`).
    pub fn new(z0: Vec<f64>, tuning: UkfConfig) -> Self {
        let a = z0.len();
        let n = a as f64;
        let lambda = tuning.alpha * tuning.alpha * (n + tuning.kappa) - n;
        let r = Matrix3::identity() * tuning.measurement_noise_variance;
        let mut filter = WeightUkf {
            a,
            tuning,
            gamma: (n + lambda).sqrt(),
            r,
            z: z0,
            s: vec![0.0; a * a],
            gain_root: vec![0.0; ERROR_DIM * a],
            cross: vec![0.0; a * ERROR_DIM],
            sigma: vec![0.0; a],
            work: vec![0.0; ERROR_DIM * a],
            l_y: Matrix3::identity(),
            mean_offset: Vector3::zeros(),
            trace_stored: 0.0,
            trace_pending: 0.0,
            downdate_pending: false,
            prepared: false,
            fault: None,
            missed_ticks: 0,
        };
        filter.reset_covariance();
        filter
    }

    pub fn weights(&self) -> &[f64] {
        &self.z
    }

    pub fn weight_count(&self) -> usize {
        self.a
    }

    /// Mean of diag(P) after the last update.
    pub fn mean_diag(&self) -> f64 {
        let pending = if self.downdate_pending {
            self.trace_pending
        } else {
            0.0
        };
        (self.trace_stored - pending) / self.a as f64
    }

    /// P = SSᵀ after the last update, row-major (allocates: for tests).
    pub fn covariance(&self) -> Vec<f64> {
        let mut copy = self.clone();
        copy.apply_pending_downdate();
        let a = self.a;
        let mut p = vec![0.0; a * a];
        for r in 0..a {
            for c in 0..a {
                p[r * a + c] = (0..=r.min(c))
                    .map(|j| copy.s[j * a + r] * copy.s[j * a + c])
                    .sum();
            }
        }
        p
    }

    /// Prepares the next update from the measurement model `h` (the prediction of e at given
    /// weights, for the inputs of the coming update): applies the pending downdate, adds Q, and
    /// runs the unscented transform through the 2a+1 sigma points. Allocates nothing.
    pub fn prepare(&mut self, h: impl SigmaModel) {
        self.prepare_with(h, true);
    }

    /// Prepares the coming update once more, for another model `h` (the plant applied a command
    /// other than the one the first prepare assumed), without this tick's Q a second time.
    pub fn prepare_again(&mut self, h: impl SigmaModel) {
        self.prepare_with(h, false);
    }

    fn prepare_with(&mut self, mut h: impl SigmaModel, time_update: bool) {
        self.prepared = false;
        if !self.apply_pending_downdate() {
            self.reset_to_fault();
            return;
        }
        if time_update {
            self.add_process_noise();
        }
        let a = self.a;
        let y0 = h.at_centre(&self.z);
        let gamma = self.gamma;
        let mut second_moment = Matrix3::zeros();
        let mut sum = Vector3::zeros();
        self.sigma.copy_from_slice(&self.z);
        for j in 0..a {
            let column = &self.s[j * a + j..(j + 1) * a];
            let point = &mut self.sigma[j..];
            for (x, s) in point.iter_mut().zip(column) {
                *x += gamma * s;
            }
            let plus = h.at_point(&self.sigma, j) - y0;
            let point = &mut self.sigma[j..];
            for ((x, s), z) in point.iter_mut().zip(column).zip(&self.z[j..]) {
                *x = z - gamma * s;
            }
            let minus = h.at_point(&self.sigma, j) - y0;
            self.sigma[j..].copy_from_slice(&self.z[j..]);
            second_moment += plus * plus.transpose() + minus * minus.transpose();
            sum += plus + minus;
            let b = (plus - minus) / (2.0 * gamma);
            self.cross[j * ERROR_DIM..(j + 1) * ERROR_DIM].copy_from_slice(b.as_slice());
        }
        let w = 0.5 / (gamma * gamma);
        let t = &self.tuning;
        let (offset, p_yy) = if t.innovation_about_sigma_mean {
            let delta = sum * w;
            let spread =
                second_moment * w + delta * delta.transpose() * (t.beta - t.alpha * t.alpha);
            (delta, spread + self.r)
        } else {
            (Vector3::zeros(), second_moment * w + self.r)
        };
        let p_yy = (p_yy + p_yy.transpose()) * 0.5;
        let finite = offset.iter().all(|v| v.is_finite()) && p_yy.iter().all(|v| v.is_finite());
        let Some(cholesky) = p_yy.cholesky().filter(|_| finite) else {
            self.reset_to_fault();
            return;
        };
        self.l_y = cholesky.l();
        self.mean_offset = offset;
        // V = B L_y⁻ᵀ, row by row: V_j = L_y⁻¹ B_j.
        let l = self.l_y;
        let (inv0, inv1, inv2) = (1.0 / l[(0, 0)], 1.0 / l[(1, 1)], 1.0 / l[(2, 2)]);
        for row in self.cross.chunks_exact_mut(ERROR_DIM) {
            let x0 = row[0] * inv0;
            let x1 = (row[1] - l[(1, 0)] * x0) * inv1;
            let x2 = (row[2] - l[(2, 0)] * x0 - l[(2, 1)] * x1) * inv2;
            row.copy_from_slice(&[x0, x1, x2]);
        }
        // U = S V, column by column of S.
        self.gain_root.fill(0.0);
        let (u0, rest) = self.gain_root.split_at_mut(a);
        let (u1, u2) = rest.split_at_mut(a);
        for j in 0..a {
            let column = &self.s[j * a + j..(j + 1) * a];
            let v = &self.cross[j * ERROR_DIM..(j + 1) * ERROR_DIM];
            for (i, s) in column.iter().enumerate() {
                u0[j + i] += s * v[0];
                u1[j + i] += s * v[1];
                u2[j + i] += s * v[2];
            }
        }
        self.trace_pending = self.gain_root.iter().map(|u| u * u).sum();
        if !self.trace_pending.is_finite() {
            self.reset_to_fault();
            return;
        }
        self.prepared = true;
    }

    /// Measurement update with the innovation about the network's plain prediction,
    /// `plain_innovation = e_k − h(ẑ_k)` (the same the EKF takes): ẑ ← ẑ + K (e_k − ŷ).
    pub fn update(&mut self, plain_innovation: &Vector3<f64>) -> Result<(), EkfFault> {
        if let Some(fault) = self.fault.take() {
            return Err(fault);
        }
        if !self.prepared {
            return Err(EkfFault::NotPrepared);
        }
        if !plain_innovation.iter().all(|v| v.is_finite()) {
            return Err(EkfFault::NonFiniteInnovation);
        }
        self.prepared = false;
        let y = self
            .l_y
            .solve_lower_triangular(&(plain_innovation - self.mean_offset))
            .unwrap_or_else(Vector3::zeros);
        let a = self.a;
        let (u0, rest) = self.gain_root.split_at(a);
        let (u1, u2) = rest.split_at(a);
        for (c, z) in self.z.iter_mut().enumerate() {
            *z += u0[c] * y.x + u1[c] * y.y + u2[c] * y.z;
        }
        self.downdate_pending = true;
        Ok(())
    }

    /// Reads what the next [`Self::update`] reads (the weights and the gain's root), as
    /// [`crate::paper::ekf::WeightEkf::touch_update_data`] does; changes nothing.
    pub fn touch_update_data(&self) -> f64 {
        self.z.iter().chain(&self.gain_root).sum()
    }

    /// S ← cholupdate(S, U_m, −1) for the three columns of U, fused into one pass over S (column
    /// k of S is final once the three downdates have passed it). False if P lost positive
    /// definiteness (S is then half-updated and must be reset).
    fn apply_pending_downdate(&mut self) -> bool {
        if !self.downdate_pending {
            return true;
        }
        self.downdate_pending = false;
        let a = self.a;
        self.work.copy_from_slice(&self.gain_root);
        let mut trace = 0.0;
        for k in 0..a {
            let column = &mut self.s[k * a + k..(k + 1) * a];
            for m in 0..ERROR_DIM {
                let x = &mut self.work[m * a + k..(m + 1) * a];
                let diag = column[0];
                let squared = diag * diag - x[0] * x[0];
                if !(squared > 0.0 && squared.is_finite()) {
                    return false;
                }
                let root = squared.sqrt();
                let (c, s) = (root / diag, x[0] / diag);
                column[0] = root;
                let inv_c = 1.0 / c;
                for (l, x) in column[1..].iter_mut().zip(&mut x[1..]) {
                    let updated = (*l - s * *x) * inv_c;
                    *l = updated;
                    *x = c * *x - s * updated;
                }
            }
            trace += column.iter().map(|l| l * l).sum::<f64>();
        }
        self.trace_stored = trace;
        true
    }

    /// `ticks` ticks passed with no measurement and no prepare (a gap): the next time update
    /// adds their Q as well (nothing when Q = 0).
    pub fn skip_ticks(&mut self, ticks: u64) {
        self.missed_ticks += ticks;
    }

    /// The time update with Q = q·I (times the ticks since the last one): S_jj ← √(S_jj² + q).
    fn add_process_noise(&mut self) {
        let ticks = 1 + std::mem::take(&mut self.missed_ticks);
        let (a, q) = (self.a, self.tuning.process_noise * ticks as f64);
        if q > 0.0 {
            for j in 0..a {
                let diag = &mut self.s[j * a + j];
                self.trace_stored += q;
                *diag = (*diag * *diag + q).sqrt();
            }
        }
    }

    fn reset_to_fault(&mut self) {
        self.reset_covariance();
        self.fault = Some(EkfFault::Reset);
    }

    /// Length of a checkpoint: the weights, then S's lower triangle column by column.
    pub fn checkpoint_len(&self) -> usize {
        self.a + self.a * (self.a + 1) / 2
    }

    /// Writes the weights and S after the last update to `out` ([`Self::checkpoint_len`] long).
    /// Applies a pending downdate first (the work the next `prepare` would have done).
    pub fn write_checkpoint(&mut self, out: &mut [f64]) {
        if !self.apply_pending_downdate() {
            self.reset_to_fault();
        }
        let a = self.a;
        let (weights, triangle) = out.split_at_mut(a);
        weights.copy_from_slice(&self.z);
        let mut i = 0;
        for j in 0..a {
            let column = &self.s[j * a + j..(j + 1) * a];
            triangle[i..i + column.len()].copy_from_slice(column);
            i += column.len();
        }
    }

    /// Restores a state written by [`Self::write_checkpoint`]; refuses one of the wrong length,
    /// with non-finite numbers or a non-positive diagonal of S, leaving the filter as it was.
    pub fn restore_checkpoint(&mut self, data: &[f64]) -> Result<(), String> {
        check_checkpoint(data, self.checkpoint_len())?;
        let a = self.a;
        let (weights, triangle) = data.split_at(a);
        let mut i = 0;
        for j in 0..a {
            if triangle[i] <= 0.0 {
                return Err(format!("checkpoint's S has a non-positive diagonal at {j}"));
            }
            i += a - j;
        }
        self.z.copy_from_slice(weights);
        let mut i = 0;
        let mut trace = 0.0;
        for j in 0..a {
            let column = &mut self.s[j * a + j..(j + 1) * a];
            column.copy_from_slice(&triangle[i..i + a - j]);
            trace += column.iter().map(|l| l * l).sum::<f64>();
            i += a - j;
        }
        self.trace_stored = trace;
        self.downdate_pending = false;
        self.prepared = false;
        self.fault = None;
        self.missed_ticks = 0;
        Ok(())
    }

    /// S ← √p0·I (P ← P0), forgetting any prepared update; the weights are kept.
    pub fn reset_covariance(&mut self) {
        let a = self.a;
        self.s.fill(0.0);
        let root = self.tuning.p0.sqrt();
        for j in 0..a {
            self.s[j * a + j] = root;
        }
        self.trace_stored = self.tuning.p0 * a as f64;
        self.downdate_pending = false;
        self.prepared = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper::ekf::tests::{assert_recovered, model};
    use nalgebra::{DMatrix, DVector};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal, Uniform};

    /// The textbook tuning (α = 1e-3, β = 2, κ = 0) with these P0, R and Q.
    fn tuning(p0: f64, r: f64, q: f64) -> UkfConfig {
        UkfConfig {
            p0,
            measurement_noise_variance: r,
            process_noise: q,
            ..UkfConfig::default()
        }
    }

    #[test]
    fn preparing_again_for_other_inputs_is_preparing_for_them_once() {
        let mut ukf = WeightUkf::new(vec![0.3, -0.2, 0.5, 0.1], tuning(2.0, 1e-3, 1e-4));
        // A measured update first, so that a downdate is pending and Q is added.
        ukf.prepare(|z: &[f64]| model(z, 0.4));
        ukf.update(&Vector3::new(0.05, -0.02, 0.01)).unwrap();
        ukf.skip_ticks(2);
        let mut again = ukf.clone();
        again.prepare(|z: &[f64]| model(z, 0.4));
        again.prepare_again(|z: &[f64]| model(z, -1.1));
        let mut once = ukf.clone();
        once.prepare(|z: &[f64]| model(z, -1.1));
        let y = Vector3::new(-0.03, 0.04, 0.02);
        again.update(&y).unwrap();
        once.update(&y).unwrap();
        assert_eq!(again.weights(), once.weights());
        assert_eq!(again.covariance(), once.covariance());
    }

    /// On a model linear in the weights, y = H z + c, the unscented transform is exact: each
    /// update equals the Kalman filter's to rounding.
    #[test]
    fn on_a_linear_model_each_update_equals_the_kalman_filter() {
        let a = 7;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let z0: Vec<f64> = (0..a).map(|_| normal.sample(&mut rng)).collect();
        for (alpha, beta, kappa) in [(1e-3, 2.0, 0.0), (0.5, 0.0, 1.0), (1.0, 2.0, 3.0 - 7.0)] {
            let t = UkfConfig {
                alpha,
                beta,
                kappa,
                ..tuning(2.0, 0.1, 0.0)
            };
            let mut ukf = WeightUkf::new(z0.clone(), t);
            let mut z = DVector::from_vec(z0.clone());
            let mut p = DMatrix::<f64>::identity(a, a) * 2.0;
            for _ in 0..5 {
                let h_matrix = DMatrix::from_fn(3, a, |_, _| normal.sample(&mut rng));
                let offset = DVector::from_fn(3, |_, _| normal.sample(&mut rng));
                let measured = DVector::from_fn(3, |_, _| normal.sample(&mut rng));
                let model = |w: &[f64]| {
                    let y = &h_matrix * DVector::from_column_slice(w) + &offset;
                    Vector3::new(y[0], y[1], y[2])
                };
                ukf.prepare(model);
                let plain = model(ukf.weights());
                let m = Vector3::new(measured[0], measured[1], measured[2]);
                ukf.update(&(m - plain)).unwrap();
                let s = &h_matrix * &p * h_matrix.transpose() + DMatrix::identity(3, 3) * 0.1;
                let gain = &p * h_matrix.transpose() * s.try_inverse().unwrap();
                z += &gain * (&measured - (&h_matrix * &z + &offset));
                p = &p - &gain * &h_matrix * &p;
            }
            let covariance = ukf.covariance();
            for r in 0..a {
                assert!((ukf.weights()[r] - z[r]).abs() < 1e-9, "α {alpha}: z[{r}]");
                for c in 0..a {
                    assert!(
                        (covariance[r * a + c] - p[(r, c)]).abs() < 1e-9,
                        "α {alpha}: P[{r},{c}]"
                    );
                }
            }
            let mean_diag = (0..a).map(|i| p[(i, i)]).sum::<f64>() / a as f64;
            assert!((ukf.mean_diag() - mean_diag).abs() < 1e-9);
        }
    }

    #[test]
    fn with_process_noise_the_diagonal_of_p_grows_by_q_between_updates() {
        let a = 5;
        let q = 0.03;
        let mut ukf = WeightUkf::new(vec![0.2; a], tuning(1.0, 0.1, q));
        let model = |w: &[f64]| Vector3::new(w[0] + w[1], (w[2] * w[3]).sin(), w[4].tanh());
        ukf.prepare(model);
        let plain = model(ukf.weights());
        ukf.update(&(Vector3::new(0.5, -0.3, 0.1) - plain)).unwrap();
        let before = ukf.covariance();
        let mean_before = ukf.mean_diag();
        // The next prepare applies the time update (then the unscented transform).
        ukf.prepare(model);
        let mut grown = ukf.clone();
        grown.prepared = false;
        let after = grown.covariance();
        for i in 0..a {
            assert!(
                (after[i * a + i] - before[i * a + i] - q).abs() < 1e-12,
                "P[{i},{i}]: {} -> {}",
                before[i * a + i],
                after[i * a + i]
            );
        }
        assert!((grown.mean_diag() - mean_before - q).abs() < 1e-12);
        // Without Q nothing grows.
        let mut still = WeightUkf::new(vec![0.2; a], tuning(1.0, 0.1, 0.0));
        still.prepare(model);
        let plain = model(still.weights());
        still
            .update(&(Vector3::new(0.5, -0.3, 0.1) - plain))
            .unwrap();
        let before = still.covariance();
        still.prepare(model);
        assert_eq!(still.covariance(), before);
    }

    #[test]
    fn recovers_known_weights_of_a_small_network_from_noisy_data() {
        // A 1-input, 2-sigmoid, 3-output network (biases included): 2·3 + 2·2 = 10 weights.
        let net = crate::paper::mlp::MlpShape {
            inputs: 2,
            hidden: 2,
            outputs: 3,
        };
        let truth = [0.8, -1.1, 0.5, 1.4, -0.6, 0.9, 2.0, -0.5, -1.5, 0.7];
        let output = |w: &[f64], x: f64| {
            let mut phi = [0.0; 2];
            net.activations(w, &[x, 1.0], &mut phi);
            Vector3::new(
                net.output(w, &phi, 0),
                net.output(w, &phi, 1),
                net.output(w, &phi, 2),
            )
        };
        let noise_variance = 1e-4;
        // Start near the truth's basin (sigmoid weights have symmetric optima).
        let start: Vec<f64> = truth.iter().map(|t| t * 0.7 + 0.05).collect();
        let mut ukf = WeightUkf::new(start, tuning(1.0, noise_variance, 0.0));
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let inputs = Uniform::new(-3.0, 3.0).unwrap();
        let noise = Normal::new(0.0, noise_variance.sqrt()).unwrap();
        for _ in 0..1500 {
            let x = inputs.sample(&mut rng);
            let measured = output(&truth, x) + Vector3::from_fn(|_, _| noise.sample(&mut rng));
            ukf.prepare(|w: &[f64]| output(w, x));
            let plain = measured - output(ukf.weights(), x);
            ukf.update(&plain).unwrap();
        }
        assert_recovered(ukf.weights(), &truth, 0.05, ukf.mean_diag());
    }

    #[test]
    fn a_checkpoint_restores_weights_and_square_root_exactly() {
        let mut ukf = WeightUkf::new(vec![0.1, -0.2, 0.3, 0.4], tuning(5.0, 1e-4, 1e-6));
        for x in [0.3, -1.2, 0.8] {
            ukf.prepare(|z: &[f64]| model(z, x));
            let plain = model(&[0.7, -1.3, 2.1, 0.8], x) - model(ukf.weights(), x);
            ukf.update(&plain).unwrap();
        }
        let expected = ukf.covariance();
        let mut data = vec![0.0; ukf.checkpoint_len()];
        ukf.write_checkpoint(&mut data);
        let mut restored = WeightUkf::new(vec![0.0; 4], tuning(5.0, 1e-4, 1e-6));
        restored.restore_checkpoint(&data).unwrap();
        assert_eq!(restored.weights(), ukf.weights());
        assert_eq!(restored.covariance(), ukf.covariance());
        for (got, want) in restored.covariance().iter().zip(&expected) {
            assert!((got - want).abs() < 1e-15);
        }
        assert!(restored.restore_checkpoint(&data[1..]).is_err());
        let mut poisoned = data.clone();
        poisoned[6] = f64::NAN;
        assert!(restored.restore_checkpoint(&poisoned).is_err());
        let mut singular = data.clone();
        singular[4] = 0.0;
        assert!(restored.restore_checkpoint(&singular).is_err());
        assert_eq!(
            restored.weights(),
            ukf.weights(),
            "a refused checkpoint changes nothing"
        );
    }

    #[test]
    fn non_finite_innovation_is_rejected_and_changes_nothing() {
        let mut ukf = WeightUkf::new(vec![0.5; 4], tuning(5.0, 1e-4, 0.0));
        ukf.prepare(|z: &[f64]| model(z, 0.3));
        assert_eq!(
            ukf.update(&Vector3::new(f64::NAN, 0.0, 0.0)),
            Err(EkfFault::NonFiniteInnovation)
        );
        assert_eq!(ukf.weights(), &[0.5; 4]);
        assert_eq!(ukf.mean_diag(), 5.0);
        ukf.prepare(|z: &[f64]| model(z, 0.3));
        assert_eq!(ukf.mean_diag(), 5.0, "no downdate without its update");
    }

    #[test]
    fn a_non_finite_model_resets_the_covariance_and_is_flagged() {
        let mut ukf = WeightUkf::new(vec![0.5; 4], tuning(5.0, 1e-4, 0.0));
        ukf.prepare(|z: &[f64]| model(z, 0.3));
        ukf.update(&Vector3::new(0.1, 0.2, 0.0)).unwrap();
        ukf.prepare(|_: &[f64]| Vector3::new(f64::INFINITY, 0.0, 0.0));
        assert_eq!(
            ukf.update(&Vector3::new(0.1, 0.0, 0.0)),
            Err(EkfFault::Reset)
        );
        assert_eq!(ukf.mean_diag(), 5.0);
        ukf.prepare(|z: &[f64]| model(z, 0.3));
        assert_eq!(ukf.update(&Vector3::new(0.1, 0.0, 0.0)), Ok(()));
    }
}
