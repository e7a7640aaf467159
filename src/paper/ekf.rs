//! Extended Kalman filter for the network weights, eqs (28)-(32), with a 3-dimensional
//! measurement (the error vector) and, as in the paper, no process noise (z_{k+1} = z_k) unless
//! one is asked for: with Q = q·I, P grows by Q between updates ([`WeightEkf::with_process_noise`]).
//!
//! The covariance update is where the time goes (P is a×a, a = 135), and it is bound by passes
//! over P's memory, not by arithmetic (measured: docs/realtime.md, *Performance*). So:
//! - The gain is never formed. With S = ∇P∇ᵀ + R = LLᵀ (Cholesky) and N = L⁻¹∇P, eq (31)'s
//!   K i equals Nᵀ(L⁻¹ i) and eq (29)'s K∇P equals NᵀN, a rank-3, exactly symmetric downdate.
//! - One pass over P per tick: the downdate of tick k is applied in the same pass that forms
//!   M = ∇_{k+1} P for the next tick ([`WeightEkf::prepare`]). P is stored in column panels
//!   ([`panels`]), so the pass streams through memory in order and keeps its share of M in
//!   registers; each M entry is still summed row by row, so the numbers do not depend on it. A
//!   portable build runs this pass with AVX2 too, when the CPU has it ([`pass_over_p`]).
//! - Everything that does not need the measurement (S, L and N) is done in that pass too. The
//!   controller runs it after its command has gone out, so all that is left on the latency path
//!   ([`WeightEkf::update`]) is a 3×3 triangular solve and ẑ += Nᵀy.

mod panels;

use nalgebra::{Matrix3, Vector3};

use crate::paper::networks::ERROR_DIM;
use panels::{PanelMatrix, WIDTH};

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
    /// P, exactly symmetric, *before* the pending downdate.
    p: PanelMatrix,
    /// ∇ of the coming update, row-major 3×a.
    jacobian: Vec<f64>,
    /// M = ∇P (with the pending downdate applied), 3 rows of [`PanelMatrix::padded_len`].
    projected: Vec<f64>,
    /// N = L⁻¹M of the prepared update, laid out as `projected`; after that update, its NᵀN is
    /// still to be subtracted from `p`.
    downdate: Vec<f64>,
    /// tr P as stored and tr NᵀN (see [`Self::refresh_traces`]).
    traces: (f64, f64),
    /// L, the Cholesky factor of the prepared update's S.
    l: Matrix3<f64>,
    downdate_pending: bool,
    prepared: bool,
    /// A fault found while preparing (S not positive definite, N not finite), reported by the
    /// next update.
    pending_fault: Option<EkfFault>,
    /// Ticks passed without a prepare since the last one (a gap): the next time update adds
    /// their Q too.
    missed_ticks: u64,
}

impl WeightEkf {
    /// Filter with initial weights `z0`, P0 = p0·I and measurement noise R = r_variance·I3.
    pub fn new(z0: Vec<f64>, p0: f64, r_variance: f64) -> Self {
        let a = z0.len();
        let p = PanelMatrix::zeros(a);
        let stride = p.padded_len();
        let mut filter = WeightEkf {
            a,
            p0,
            r: Matrix3::identity() * r_variance,
            q: 0.0,
            z: z0,
            p,
            jacobian: vec![0.0; ERROR_DIM * a],
            projected: vec![0.0; ERROR_DIM * stride],
            downdate: vec![0.0; ERROR_DIM * stride],
            traces: (0.0, 0.0),
            l: Matrix3::identity(),
            downdate_pending: false,
            prepared: false,
            pending_fault: None,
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
        let a = self.a;
        let mut p = self.p.to_row_major();
        if self.downdate_pending {
            let (n0, n1, n2) = rows3(&self.downdate, self.stride());
            for (r, row) in p.chunks_exact_mut(a).enumerate() {
                for c in 0..a {
                    row[c] -= n0[r] * n0[c] + n1[r] * n1[c] + n2[r] * n2[c];
                }
            }
        }
        p
    }

    /// Length of a row of N and M (a, padded to whole panels of P).
    fn stride(&self) -> usize {
        self.p.padded_len()
    }

    /// Mean of diag(P) after the last update (the paper's Figure 1 (g)).
    pub fn mean_diag(&self) -> f64 {
        let (stored, downdate) = self.traces;
        let pending = if self.downdate_pending { downdate } else { 0.0 };
        (stored - pending) / self.a as f64
    }

    /// The traces [`Self::mean_diag`] reads, once P or N has changed: tr P as stored, and
    /// tr NᵀN, what the downdate of the prepared update takes from it.
    fn refresh_traces(&mut self) {
        let stored: f64 = (0..self.a).map(|i| self.p.get(i, i)).sum();
        let downdate: f64 = self.downdate.iter().map(|n| n * n).sum();
        self.traces = (stored, downdate);
    }

    /// `ticks` ticks passed with no measurement and no prepare (a gap): z_{k+1} = z_k + w_k
    /// still held over each, so the next time update adds their Q as well (nothing when Q = 0).
    pub fn skip_ticks(&mut self, ticks: u64) {
        self.missed_ticks += ticks;
    }

    /// Sets ∇ for the next update: `fill(z, ∇)` writes the 3×a row-major Jacobian at the
    /// current weights. Then the time update P ← P + Q (times the ticks since the last one), one
    /// pass over P that applies the pending downdate and forms M = ∇P, and everything of eqs
    /// (29)-(31) that does not need the measurement: S = M∇ᵀ + R, its Cholesky factor L and
    /// N = L⁻¹M. What is left for [`Self::update`] is a 3×3 solve and ẑ += Nᵀy.
    pub fn prepare(&mut self, fill: impl FnOnce(&[f64], &mut [f64])) {
        self.prepare_with(fill, true);
    }

    /// Prepares the coming update once more, for another ∇ (the plant applied a command other
    /// than the one the first prepare assumed): the same pass, without this tick's time update
    /// a second time (the first prepare applied it, and the pending downdate).
    pub fn prepare_again(&mut self, fill: impl FnOnce(&[f64], &mut [f64])) {
        self.prepare_with(fill, false);
    }

    fn prepare_with(&mut self, fill: impl FnOnce(&[f64], &mut [f64]), time_update: bool) {
        fill(&self.z, &mut self.jacobian);
        let a = self.a;
        let q = match time_update {
            true => self.q * (1 + std::mem::take(&mut self.missed_ticks)) as f64,
            false => 0.0,
        };
        if q > 0.0 {
            self.p.add_to_diagonal(q);
        }
        if !self.downdate_pending {
            // N = 0 downdates nothing: p − (0·0 + 0·0 + 0·0) = p, bit for bit.
            self.downdate.fill(0.0);
        }
        self.downdate_pending = false;
        let n = rows3(&self.downdate, self.stride());
        let g = rows3(&self.jacobian, a);
        pass_over_p(&mut self.p, n, g, &mut self.projected);
        self.pending_fault = self.factor_innovation_covariance().err();
        self.refresh_traces();
        self.prepared = true;
    }

    /// S = M∇ᵀ + R (eq 31's innovation covariance), S = LLᵀ, and N = L⁻¹M, column by column
    /// (forward substitution), into `downdate`. An S that is not positive definite, or an N that
    /// is not finite, is a fault the update reports (and resets P on).
    fn factor_innovation_covariance(&mut self) -> Result<(), EkfFault> {
        let a = self.a;
        let (m0, m1, m2) = rows3(&self.projected, self.stride());
        let (g0, g1, g2) = rows3(&self.jacobian, a);
        let (ms, gs) = ([m0, m1, m2], [g0, g1, g2]);
        let mut s = Matrix3::zeros();
        for c in 0..a {
            for i in 0..ERROR_DIM {
                for j in 0..ERROR_DIM {
                    s[(i, j)] += ms[i][c] * gs[j][c];
                }
            }
        }
        let s = s + self.r;
        let s = (s + s.transpose()) * 0.5;
        let l = s.cholesky().ok_or(EkfFault::Reset)?.l();
        let (inv0, inv1, inv2) = (1.0 / l[(0, 0)], 1.0 / l[(1, 1)], 1.0 / l[(2, 2)]);
        let (l10, l20, l21) = (l[(1, 0)], l[(2, 0)], l[(2, 1)]);
        let stride = self.stride();
        let (n0, rest) = self.downdate.split_at_mut(stride);
        let (n1, n2) = rest.split_at_mut(stride);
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
        self.l = l;
        if finite { Ok(()) } else { Err(EkfFault::Reset) }
    }

    /// Measurement update with innovation i = e_k − h(ẑ_k), eqs (29)-(32): with y = L⁻¹i,
    /// eq (31)'s K i is Nᵀy.
    pub fn update(&mut self, innovation: &Vector3<f64>) -> Result<(), EkfFault> {
        if !self.prepared {
            return Err(EkfFault::NotPrepared);
        }
        if !innovation.iter().all(|v| v.is_finite()) {
            return Err(EkfFault::NonFiniteInnovation);
        }
        self.prepared = false;
        if let Some(fault) = self.pending_fault.take() {
            self.reset_covariance();
            return Err(fault);
        }
        let y = self
            .l
            .solve_lower_triangular(innovation)
            .unwrap_or_else(Vector3::zeros);
        let (n0, n1, n2) = rows3(&self.downdate, self.stride());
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
        let (n0, n1, n2) = rows3(&self.downdate, self.stride());
        let pending = if self.downdate_pending { 1.0 } else { 0.0 };
        let mut i = 0;
        for r in 0..a {
            for c in r..a {
                let downdate = n0[r] * n0[c] + n1[r] * n1[c] + n2[r] * n2[c];
                triangle[i] = self.p.get(r, c) - pending * downdate;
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
                self.p.set_symmetric(r, c, triangle[i]);
                i += 1;
            }
        }
        self.downdate.fill(0.0);
        self.downdate_pending = false;
        self.prepared = false;
        self.missed_ticks = 0;
        self.refresh_traces();
        Ok(())
    }

    /// P ← P0 = p0·I, forgetting any pending downdate; the weights are kept.
    pub fn reset_covariance(&mut self) {
        self.p.set_identity(self.p0);
        self.downdate.fill(0.0);
        self.downdate_pending = false;
        self.prepared = false;
        self.pending_fault = None;
        self.refresh_traces();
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

/// The three rows of a 3×`stride` row-major matrix.
fn rows3(matrix: &[f64], stride: usize) -> Rows3<'_> {
    let (r0, rest) = matrix.split_at(stride);
    let (r1, r2) = rest.split_at(stride);
    (r0, r1, &r2[..stride])
}

/// The pass over P, panel by panel: the pending downdate N, ∇ and M = ∇P laid out as
/// [`WeightEkf`] keeps them. On x86-64 it runs with AVX2 whenever the CPU has it, also in a build
/// for the portable baseline (which has only SSE2 and takes about twice as long over P); it is the
/// same operations in the same order either way (no FMA in either), so the numbers are the same
/// bit for bit.
fn pass_over_p(p: &mut PanelMatrix, n: Rows3, g: Rows3, projected: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { pass_over_p_avx2(p, n, g, projected) };
    }
    sweep_panels(p, n, g, projected)
}

/// [`pass_over_p`] compiled with AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pass_over_p_avx2(p: &mut PanelMatrix, n: Rows3, g: Rows3, projected: &mut [f64]) {
    sweep_panels(p, n, g, projected)
}

/// Three rows of a 3-row matrix.
type Rows3<'a> = (&'a [f64], &'a [f64], &'a [f64]);

/// The body of both copies of [`pass_over_p`] (called directly, it runs with the build's own CPU
/// features).
#[inline(always)]
fn sweep_panels(p: &mut PanelMatrix, n: Rows3, g: Rows3, projected: &mut [f64]) {
    let stride = p.padded_len();
    let (m0, rest) = projected.split_at_mut(stride);
    let (m1, m2) = rest.split_at_mut(stride);
    let m = [m0, m1, m2].map(|row| row.chunks_exact_mut(WIDTH));
    let [mut m0, mut m1, mut m2] = m;
    for (b, panel) in p.panels_mut().enumerate() {
        let out = [&mut m0, &mut m1, &mut m2].map(|m| m.next().expect("one block a panel"));
        pass_over_panel(panel, b * WIDTH, n, g, out);
    }
}

/// One panel of the pass over P (its columns `start..start + WIDTH`): for each row r in order,
/// p[r, c] −= Σ_k N[k, r] N[k, c] (the pending downdate), then M[j, c] += ∇[j, r] p[r, c]. M's
/// block stays in registers through the sweep, and each M entry is summed over r in the same
/// order as a row-by-row pass would.
#[inline(always)]
fn pass_over_panel(
    panel: &mut [f64],
    start: usize,
    (n0, n1, n2): Rows3,
    (g0, g1, g2): Rows3,
    out: [&mut [f64]; ERROR_DIM],
) {
    let block = |row: &[f64]| -> [f64; WIDTH] {
        row[start..start + WIDTH]
            .try_into()
            .expect("N is padded to whole panels")
    };
    let n = [block(n0), block(n1), block(n2)];
    let mut m = [[0.0; WIDTH]; ERROR_DIM];
    let rows = panel.len() / WIDTH;
    let (d0, d1, d2) = (&n0[..rows], &n1[..rows], &n2[..rows]);
    let (g0, g1, g2) = (&g0[..rows], &g1[..rows], &g2[..rows]);
    for (r, row) in panel.chunks_exact_mut(WIDTH).enumerate() {
        let (d, g) = ([d0[r], d1[r], d2[r]], [g0[r], g1[r], g2[r]]);
        for k in 0..WIDTH {
            let value = row[k] - (d[0] * n[0][k] + d[1] * n[1][k] + d[2] * n[2][k]);
            row[k] = value;
            for j in 0..ERROR_DIM {
                m[j][k] += g[j] * value;
            }
        }
    }
    for (out, m) in out.into_iter().zip(&m) {
        out.copy_from_slice(m);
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
    fn preparing_again_for_other_inputs_is_preparing_for_them_once() {
        let mut ekf = WeightEkf::new(vec![0.3, -0.2, 0.5, 0.1], 2.0, 1e-3).with_process_noise(1e-4);
        // A measured update first, so that a downdate is pending and Q is added.
        ekf.prepare(|z, jac| model_jacobian(z, 0.4, jac));
        ekf.update(&Vector3::new(0.05, -0.02, 0.01)).unwrap();
        ekf.skip_ticks(2);
        let mut again = ekf.clone();
        again.prepare(|z, jac| model_jacobian(z, 0.4, jac));
        again.prepare_again(|z, jac| model_jacobian(z, -1.1, jac));
        let mut once = ekf.clone();
        once.prepare(|z, jac| model_jacobian(z, -1.1, jac));
        let y = Vector3::new(-0.03, 0.04, 0.02);
        again.update(&y).unwrap();
        once.update(&y).unwrap();
        assert_eq!(again.weights(), once.weights());
        assert_eq!(again.covariance(), once.covariance());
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

    /// The panel pass gives, bit for bit, what the plain row-major pass gives (downdate each
    /// entry, then M summed over the rows in order; then S, L, N and ẑ += Nᵀy), for a size that
    /// needs two full panels and a padded one.
    #[test]
    fn the_panel_pass_is_bit_identical_to_a_row_major_pass() {
        let a = 2 * WIDTH + 3;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let z0: Vec<f64> = (0..a).map(|_| normal.sample(&mut rng)).collect();
        let mut ekf = WeightEkf::new(z0.clone(), 2.0, 0.1);
        let (mut z, mut p) = (z0, vec![0.0; a * a]);
        (0..a).for_each(|i| p[i * a + i] = 2.0);
        let mut n = vec![0.0; 3 * a];
        for tick in 0..6 {
            let jac: Vec<f64> = (0..3 * a).map(|_| normal.sample(&mut rng)).collect();
            let innovation = Vector3::from_fn(|_, _| normal.sample(&mut rng));
            ekf.prepare(|_, out| out.copy_from_slice(&jac));
            ekf.update(&innovation).unwrap();
            let mut m = vec![0.0; 3 * a];
            for r in 0..a {
                for c in 0..a {
                    let pending = if tick > 0 { 1.0 } else { 0.0 };
                    let d: f64 = (0..3).map(|k| pending * n[k * a + r] * n[k * a + c]).sum();
                    p[r * a + c] -= d;
                    for j in 0..3 {
                        m[j * a + c] += jac[j * a + r] * p[r * a + c];
                    }
                }
            }
            let s = Matrix3::from_fn(|i, j| {
                let dot: f64 = (0..a).map(|c| m[i * a + c] * jac[j * a + c]).sum();
                dot + if i == j { 0.1 } else { 0.0 }
            });
            let l = ((s + s.transpose()) * 0.5).cholesky().unwrap().l();
            let y = l.solve_lower_triangular(&innovation).unwrap();
            for c in 0..a {
                let x0 = m[c] * (1.0 / l[(0, 0)]);
                let x1 = (m[a + c] - l[(1, 0)] * x0) * (1.0 / l[(1, 1)]);
                let x2 = (m[2 * a + c] - l[(2, 0)] * x0 - l[(2, 1)] * x1) * (1.0 / l[(2, 2)]);
                (n[c], n[a + c], n[2 * a + c]) = (x0, x1, x2);
                z[c] += x0 * y.x + x1 * y.y + x2 * y.z;
            }
        }
        assert_eq!(ekf.weights(), z.as_slice());
        let mut expected = p.clone();
        for r in 0..a {
            for c in 0..a {
                expected[r * a + c] -= (0..3).map(|k| n[k * a + r] * n[k * a + c]).sum::<f64>();
            }
        }
        assert_eq!(ekf.covariance(), expected);
    }

    #[test]
    fn the_pass_with_avx2_is_bit_identical_to_the_pass_as_built() {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let normal = Normal::new(0.0, 1.0).unwrap();
            for a in [19, 135] {
                let mut p = PanelMatrix::zeros(a);
                for r in 0..a {
                    for c in r..a {
                        p.set_symmetric(r, c, normal.sample(&mut rng));
                    }
                }
                let stride = p.padded_len();
                let mut random =
                    |len| -> Vec<f64> { (0..len).map(|_| normal.sample(&mut rng) * 0.1).collect() };
                let (n, g) = (random(3 * stride), random(3 * a));
                let (mut as_built, mut with_avx2) = (p.clone(), p);
                let (mut m_as_built, mut m_with_avx2) =
                    (vec![0.0; 3 * stride], vec![0.0; 3 * stride]);
                let (n, g) = (rows3(&n, stride), rows3(&g, a));
                sweep_panels(&mut as_built, n, g, &mut m_as_built);
                // SAFETY: the CPU has AVX2, checked above.
                unsafe { pass_over_p_avx2(&mut with_avx2, n, g, &mut m_with_avx2) };
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&as_built.to_row_major()),
                    bits(&with_avx2.to_row_major())
                );
                assert_eq!(bits(&m_as_built), bits(&m_with_avx2));
                assert!(m_as_built.iter().any(|m| *m != 0.0));
            }
            return;
        }
        eprintln!("skipped: this CPU has no AVX2, so the pass only ever runs as built");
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
