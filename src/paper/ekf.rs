//! Extended Kalman filter for the network weights, eqs (28)-(32), with a 3-dimensional
//! measurement (the error vector) and, as in the paper, no process noise (z_{k+1} = z_k) unless
//! one is asked for: with Q = q·I, P grows by Q between updates ([`WeightEkf::with_process_noise`]).
//!
//! The covariance update is where the time goes (P is a×a, a = 135), and it is bound by passes
//! over P's memory, not by arithmetic (measured: docs/realtime.md, *Performance*). So:
//! - The gain is never formed. With S = ∇P∇ᵀ + R = LLᵀ (Cholesky) and N = L⁻¹∇P, eq (31)'s
//!   K i equals Nᵀ(L⁻¹ i) and eq (29)'s K∇P equals NᵀN, a rank-3, exactly symmetric downdate.
//! - One pass over P per tick: the downdate of tick k is applied in the same pass that forms
//!   M = ∇_{k+1} P for the next tick ([`WeightEkf::prepare`]). The controller runs that pass after
//!   its command has gone out, so it is off the latency path.

use nalgebra::{Matrix3, Vector3};

use crate::paper::networks::ERROR_DIM;

/// Why an update was not applied as it stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EkfFault {
    /// [`WeightEkf::update`] was called without a [`WeightEkf::prepare`] since the last update.
    NotPrepared,
    /// The innovation was not finite: the update was skipped, the filter is unchanged.
    NonFiniteInnovation,
    /// S was not positive definite or the step was not finite: P was reset to P0 (weights kept).
    Reset,
}

#[derive(Debug, Clone)]
pub struct WeightEkf {
    a: usize,
    p0: f64,
    r: Matrix3<f64>,
    /// q of Q = q·I, added to P between updates (0: the paper).
    q: f64,
    z: Vec<f64>,
    /// P, row-major a×a, exactly symmetric, *before* the pending downdate.
    p: Vec<f64>,
    /// ∇ of the coming update, row-major 3×a.
    jacobian: Vec<f64>,
    /// M = ∇P (with the pending downdate applied), row-major 3×a.
    projected: Vec<f64>,
    /// N = L⁻¹M of the last update, whose NᵀN is still to be subtracted from `p`.
    downdate: Vec<f64>,
    downdate_pending: bool,
    prepared: bool,
    /// Ticks passed without a prepare since the last one (a gap): the next time update adds
    /// their Q too.
    missed_ticks: u64,
}

impl WeightEkf {
    /// Filter with initial weights `z0`, P0 = p0·I and measurement noise R = r_variance·I3.
    pub fn new(z0: Vec<f64>, p0: f64, r_variance: f64) -> Self {
        let a = z0.len();
        let mut filter = WeightEkf {
            a,
            p0,
            r: Matrix3::identity() * r_variance,
            q: 0.0,
            z: z0,
            p: vec![0.0; a * a],
            jacobian: vec![0.0; ERROR_DIM * a],
            projected: vec![0.0; ERROR_DIM * a],
            downdate: vec![0.0; ERROR_DIM * a],
            downdate_pending: false,
            prepared: false,
            missed_ticks: 0,
        };
        filter.reset_covariance();
        filter
    }

    /// The same filter with process noise Q = q·I: z_{k+1} = z_k + w_k, w_k ~ N(0, Q).
    pub fn with_process_noise(mut self, q: f64) -> Self {
        self.q = q;
        self
    }

    pub fn weights(&self) -> &[f64] {
        &self.z
    }

    pub fn weight_count(&self) -> usize {
        self.a
    }

    /// P as it stands after the last update (allocates: for tests and checkpoints).
    pub fn covariance(&self) -> Vec<f64> {
        let mut p = self.p.clone();
        if self.downdate_pending {
            apply_downdate(&mut p, &self.downdate, self.a);
        }
        p
    }

    /// Mean of diag(P) after the last update (the paper's Figure 1 (g)).
    pub fn mean_diag(&self) -> f64 {
        let a = self.a;
        let stored: f64 = (0..a).map(|i| self.p[i * a + i]).sum();
        let pending: f64 = if self.downdate_pending {
            self.downdate.iter().map(|n| n * n).sum()
        } else {
            0.0
        };
        (stored - pending) / a as f64
    }

    /// `ticks` ticks passed with no measurement and no prepare (a gap): z_{k+1} = z_k + w_k
    /// still held over each, so the next time update adds their Q as well (nothing when Q = 0).
    pub fn skip_ticks(&mut self, ticks: u64) {
        self.missed_ticks += ticks;
    }

    /// Sets ∇ for the next update: `fill(z, ∇)` writes the 3×a row-major Jacobian at the
    /// current weights. Then the time update P ← P + Q (times the ticks since the last one) and
    /// one pass over P that applies the pending downdate and forms M = ∇P.
    pub fn prepare(&mut self, fill: impl FnOnce(&[f64], &mut [f64])) {
        fill(&self.z, &mut self.jacobian);
        let a = self.a;
        let q = self.q * (1 + std::mem::take(&mut self.missed_ticks)) as f64;
        if q > 0.0 {
            for i in 0..a {
                self.p[i * a + i] += q;
            }
        }
        self.projected.fill(0.0);
        let (m0, rest) = self.projected.split_at_mut(a);
        let (m1, m2) = rest.split_at_mut(a);
        let (n0, n1, n2) = rows3(&self.downdate, a);
        let (g0, g1, g2) = rows3(&self.jacobian, a);
        let pending = if self.downdate_pending { 1.0 } else { 0.0 };
        // Two rows per sweep over the columns: the N and M rows are loaded once for both.
        let mut rows = self.p.chunks_exact_mut(2 * a);
        for (pair, rows2) in (&mut rows).enumerate() {
            let (row0, row1) = rows2.split_at_mut(a);
            let (r0, r1) = (2 * pair, 2 * pair + 1);
            let d0 = [n0[r0] * pending, n1[r0] * pending, n2[r0] * pending];
            let d1 = [n0[r1] * pending, n1[r1] * pending, n2[r1] * pending];
            let (j0, j1) = ([g0[r0], g1[r0], g2[r0]], [g0[r1], g1[r1], g2[r1]]);
            for c in 0..a {
                let p0 = row0[c] - (d0[0] * n0[c] + d0[1] * n1[c] + d0[2] * n2[c]);
                let p1 = row1[c] - (d1[0] * n0[c] + d1[1] * n1[c] + d1[2] * n2[c]);
                row0[c] = p0;
                row1[c] = p1;
                m0[c] = m0[c] + j0[0] * p0 + j1[0] * p1;
                m1[c] = m1[c] + j0[1] * p0 + j1[1] * p1;
                m2[c] = m2[c] + j0[2] * p0 + j1[2] * p1;
            }
        }
        let last = rows.into_remainder();
        if !last.is_empty() {
            let r = a - 1;
            let d = [n0[r] * pending, n1[r] * pending, n2[r] * pending];
            let j = [g0[r], g1[r], g2[r]];
            for c in 0..a {
                let p = last[c] - (d[0] * n0[c] + d[1] * n1[c] + d[2] * n2[c]);
                last[c] = p;
                m0[c] += j[0] * p;
                m1[c] += j[1] * p;
                m2[c] += j[2] * p;
            }
        }
        self.downdate_pending = false;
        self.prepared = true;
    }

    /// Measurement update with innovation i = e_k − h(ẑ_k), eqs (29)-(32).
    pub fn update(&mut self, innovation: &Vector3<f64>) -> Result<(), EkfFault> {
        if !self.prepared {
            return Err(EkfFault::NotPrepared);
        }
        if !innovation.iter().all(|v| v.is_finite()) {
            return Err(EkfFault::NonFiniteInnovation);
        }
        self.prepared = false;
        let a = self.a;
        let (m0, m1, m2) = rows3(&self.projected, a);
        let (g0, g1, g2) = rows3(&self.jacobian, a);
        // S = ∇P∇ᵀ + R, the innovation covariance of eq (31).
        let dot = |x: &[f64], y: &[f64]| -> f64 { x.iter().zip(y).map(|(x, y)| x * y).sum() };
        let (ms, gs) = ([m0, m1, m2], [g0, g1, g2]);
        let s = Matrix3::from_fn(|i, j| dot(ms[i], gs[j])) + self.r;
        let s = (s + s.transpose()) * 0.5;
        let Some(cholesky) = s.cholesky() else {
            self.reset_covariance();
            return Err(EkfFault::Reset);
        };
        let l = cholesky.l();
        let y = l
            .solve_lower_triangular(innovation)
            .unwrap_or_else(Vector3::zeros);
        // N = L⁻¹M, column by column (forward substitution).
        let (inv0, inv1, inv2) = (1.0 / l[(0, 0)], 1.0 / l[(1, 1)], 1.0 / l[(2, 2)]);
        let (l10, l20, l21) = (l[(1, 0)], l[(2, 0)], l[(2, 1)]);
        let (n0, rest) = self.downdate.split_at_mut(a);
        let (n1, n2) = rest.split_at_mut(a);
        let mut finite = true;
        for c in 0..a {
            let x0 = m0[c] * inv0;
            let x1 = (m1[c] - l10 * x0) * inv1;
            let x2 = (m2[c] - l20 * x0 - l21 * x1) * inv2;
            n0[c] = x0;
            n1[c] = x1;
            n2[c] = x2;
            finite &= (x0 + x1 + x2).is_finite();
        }
        if !finite {
            self.reset_covariance();
            return Err(EkfFault::Reset);
        }
        // ẑ ← ẑ + K i = ẑ + Nᵀ y, eq (30).
        for (c, z) in self.z.iter_mut().enumerate() {
            *z += n0[c] * y.x + n1[c] * y.y + n2[c] * y.z;
        }
        self.downdate_pending = true;
        Ok(())
    }

    /// Reads what the next [`Self::update`] reads (the weights, ∇ and P∇ᵀ) and the buffer it
    /// writes, so a process that knows when its measurement comes can have them in its caches
    /// by then; changes nothing. The sum only keeps the reads from being optimised away.
    pub fn touch_update_data(&self) -> f64 {
        [&self.z, &self.jacobian, &self.projected, &self.downdate]
            .iter()
            .map(|data| data.iter().sum::<f64>())
            .sum()
    }

    /// Length of a checkpoint: the weights, then P's upper triangle row by row.
    pub fn checkpoint_len(&self) -> usize {
        self.a + self.a * (self.a + 1) / 2
    }

    /// Writes the filter's state after the last update (weights, P's upper triangle) to `out`,
    /// which must be [`Self::checkpoint_len`] long. Allocates nothing.
    pub fn write_checkpoint(&self, out: &mut [f64]) {
        let a = self.a;
        let (weights, triangle) = out.split_at_mut(a);
        weights.copy_from_slice(&self.z);
        let (n0, n1, n2) = rows3(&self.downdate, a);
        let pending = if self.downdate_pending { 1.0 } else { 0.0 };
        let mut i = 0;
        for r in 0..a {
            for c in r..a {
                let downdate = n0[r] * n0[c] + n1[r] * n1[c] + n2[r] * n2[c];
                triangle[i] = self.p[r * a + c] - pending * downdate;
                i += 1;
            }
        }
    }

    /// Restores a state written by [`Self::write_checkpoint`]; refuses one of the wrong length
    /// or with non-finite numbers, leaving the filter as it was.
    pub fn restore_checkpoint(&mut self, data: &[f64]) -> Result<(), String> {
        check_checkpoint(data, self.checkpoint_len())?;
        let a = self.a;
        let (weights, triangle) = data.split_at(a);
        self.z.copy_from_slice(weights);
        let mut i = 0;
        for r in 0..a {
            for c in r..a {
                self.p[r * a + c] = triangle[i];
                self.p[c * a + r] = triangle[i];
                i += 1;
            }
        }
        self.downdate.fill(0.0);
        self.downdate_pending = false;
        self.prepared = false;
        self.missed_ticks = 0;
        Ok(())
    }

    /// P ← P0 = p0·I, forgetting any pending downdate; the weights are kept.
    pub fn reset_covariance(&mut self) {
        let a = self.a;
        self.p.fill(0.0);
        for i in 0..a {
            self.p[i * a + i] = self.p0;
        }
        self.downdate.fill(0.0);
        self.downdate_pending = false;
        self.prepared = false;
    }
}

/// A checkpoint's length and numbers, as either filter's `restore_checkpoint` checks them.
pub(crate) fn check_checkpoint(data: &[f64], expected_len: usize) -> Result<(), String> {
    if data.len() != expected_len {
        return Err(format!(
            "checkpoint has {} numbers, this filter needs {expected_len}",
            data.len()
        ));
    }
    if !data.iter().all(|v| v.is_finite()) {
        return Err("checkpoint holds non-finite numbers".to_string());
    }
    Ok(())
}

fn rows3(matrix: &[f64], a: usize) -> (&[f64], &[f64], &[f64]) {
    let (r0, rest) = matrix.split_at(a);
    let (r1, r2) = rest.split_at(a);
    (r0, r1, &r2[..a])
}

fn apply_downdate(p: &mut [f64], n: &[f64], a: usize) {
    let (n0, n1, n2) = rows3(n, a);
    for (r, row) in p.chunks_exact_mut(a).enumerate() {
        for c in 0..a {
            row[c] -= n0[r] * n0[c] + n1[r] * n1[c] + n2[r] * n2[c];
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal, Uniform};

    /// A small model, nonlinear in its weights: y = [z0 + z1·x, z2·sin(x), tanh(z3·x)].
    pub(crate) fn model(z: &[f64], x: f64) -> Vector3<f64> {
        Vector3::new(z[0] + z[1] * x, z[2] * x.sin(), (z[3] * x).tanh())
    }

    fn model_jacobian(z: &[f64], x: f64, jac: &mut [f64]) {
        jac.fill(0.0);
        jac[0] = 1.0;
        jac[1] = x;
        jac[4 + 2] = x.sin();
        jac[8 + 3] = x * (1.0 - (z[3] * x).tanh().powi(2));
    }

    #[test]
    fn recovers_known_weights_from_noisy_data() {
        let truth = [0.7, -1.3, 2.1, 0.8];
        let noise_variance = 1e-4;
        let mut ekf = WeightEkf::new(vec![0.0; 4], 5.0, noise_variance);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let inputs = Uniform::new(-2.0, 2.0).unwrap();
        let noise = Normal::new(0.0, noise_variance.sqrt()).unwrap();
        for _ in 0..400 {
            let x = inputs.sample(&mut rng);
            let measured = model(&truth, x) + Vector3::from_fn(|_, _| noise.sample(&mut rng));
            ekf.prepare(|z, jac| model_jacobian(z, x, jac));
            let innovation = measured - model(ekf.weights(), x);
            ekf.update(&innovation).unwrap();
        }
        assert_recovered(ekf.weights(), &truth, 0.02, ekf.mean_diag());
    }

    /// Every weight within `tolerance` of the truth, and P shrunk well below its start.
    pub(crate) fn assert_recovered(weights: &[f64], truth: &[f64], tolerance: f64, mean_diag: f64) {
        for (i, (estimate, truth)) in weights.iter().zip(truth).enumerate() {
            assert!(
                (estimate - truth).abs() < tolerance,
                "weight {i}: estimate {estimate} vs truth {truth}"
            );
        }
        assert!(
            mean_diag < 1e-3,
            "P should have shrunk, mean diag is {mean_diag}"
        );
    }

    /// The fused, deferred downdate gives the textbook P − K∇P and ẑ + K i.
    #[test]
    fn matches_the_textbook_update() {
        let a = 6;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let z0: Vec<f64> = (0..a).map(|_| normal.sample(&mut rng)).collect();
        let mut ekf = WeightEkf::new(z0.clone(), 2.0, 0.1);
        let mut z = nalgebra::DVector::from_vec(z0);
        let mut p = nalgebra::DMatrix::<f64>::identity(a, a) * 2.0;
        for _ in 0..5 {
            let jac: Vec<f64> = (0..3 * a).map(|_| normal.sample(&mut rng)).collect();
            let innovation = Vector3::from_fn(|_, _| normal.sample(&mut rng));
            ekf.prepare(|_, out| out.copy_from_slice(&jac));
            ekf.update(&innovation).unwrap();
            let grad = nalgebra::DMatrix::from_row_slice(3, a, &jac);
            let s = &grad * &p * grad.transpose() + nalgebra::DMatrix::identity(3, 3) * 0.1;
            let gain = &p * grad.transpose() * s.try_inverse().unwrap();
            z += &gain * nalgebra::DVector::from_column_slice(innovation.as_slice());
            p = &p - &gain * &grad * &p;
        }
        let covariance = ekf.covariance();
        for r in 0..a {
            assert!((ekf.weights()[r] - z[r]).abs() < 1e-10);
            for c in 0..a {
                assert!((covariance[r * a + c] - p[(r, c)]).abs() < 1e-10);
                assert_eq!(
                    covariance[r * a + c],
                    covariance[c * a + r],
                    "P must stay exactly symmetric"
                );
            }
        }
        let mean_diag = (0..a).map(|i| p[(i, i)]).sum::<f64>() / a as f64;
        assert!((ekf.mean_diag() - mean_diag).abs() < 1e-10);
    }

    #[test]
    fn with_process_noise_p_grows_by_q_between_updates() {
        let q = 0.02;
        let mut ekf = WeightEkf::new(vec![0.1, -0.2, 0.3, 0.4], 5.0, 1e-4).with_process_noise(q);
        let mut still = WeightEkf::new(vec![0.1, -0.2, 0.3, 0.4], 5.0, 1e-4);
        for x in [0.3, -1.2, 0.8] {
            for filter in [&mut ekf, &mut still] {
                filter.prepare(|z, jac| model_jacobian(z, x, jac));
                let innovation = model(&[0.7, -1.3, 2.1, 0.8], x) - model(filter.weights(), x);
                filter.update(&innovation).unwrap();
            }
        }
        for (filter, added) in [(&mut ekf, q), (&mut still, 0.0)] {
            let before = filter.covariance();
            filter.prepare(|z, jac| model_jacobian(z, 0.5, jac));
            let after = filter.covariance();
            for r in 0..4 {
                for c in 0..4 {
                    let expected = before[r * 4 + c] + if r == c { added } else { 0.0 };
                    assert!(
                        (after[r * 4 + c] - expected).abs() < 1e-12,
                        "q {added}: P[{r},{c}] {} -> {}",
                        before[r * 4 + c],
                        after[r * 4 + c]
                    );
                }
            }
        }
    }

    #[test]
    fn a_checkpoint_restores_weights_and_covariance_exactly() {
        let mut ekf = WeightEkf::new(vec![0.1, -0.2, 0.3, 0.4], 5.0, 1e-4);
        for x in [0.3, -1.2, 0.8] {
            ekf.prepare(|z, jac| model_jacobian(z, x, jac));
            let innovation = model(&[0.7, -1.3, 2.1, 0.8], x) - model(ekf.weights(), x);
            ekf.update(&innovation).unwrap();
        }
        // Pending downdate included: the checkpoint is the state after the last update.
        let mut data = vec![0.0; ekf.checkpoint_len()];
        ekf.write_checkpoint(&mut data);
        let mut restored = WeightEkf::new(vec![0.0; 4], 5.0, 1e-4);
        restored.restore_checkpoint(&data).unwrap();
        assert_eq!(restored.weights(), ekf.weights());
        assert_eq!(restored.covariance(), ekf.covariance());
        assert!(restored.restore_checkpoint(&data[1..]).is_err());
        let mut poisoned = data.clone();
        poisoned[7] = f64::NAN;
        assert!(restored.restore_checkpoint(&poisoned).is_err());
        assert_eq!(
            restored.weights(),
            ekf.weights(),
            "a refused checkpoint changes nothing"
        );
    }

    #[test]
    fn non_finite_innovation_is_rejected_and_changes_nothing() {
        let mut ekf = WeightEkf::new(vec![0.5; 4], 5.0, 1e-4);
        ekf.prepare(|z, jac| model_jacobian(z, 0.3, jac));
        assert_eq!(
            ekf.update(&Vector3::new(f64::NAN, 0.0, 0.0)),
            Err(EkfFault::NonFiniteInnovation)
        );
        assert_eq!(ekf.weights(), &[0.5; 4]);
        assert_eq!(ekf.mean_diag(), 5.0);
    }

    #[test]
    fn a_non_finite_jacobian_resets_the_covariance() {
        let mut ekf = WeightEkf::new(vec![0.5; 4], 5.0, 1e-4);
        ekf.prepare(|_, jac| jac.fill(f64::INFINITY));
        assert_eq!(
            ekf.update(&Vector3::new(0.1, 0.0, 0.0)),
            Err(EkfFault::Reset)
        );
        assert_eq!(ekf.weights(), &[0.5; 4]);
        assert_eq!(ekf.mean_diag(), 5.0);
    }
}
