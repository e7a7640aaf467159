//! The paper's two networks and the measurement model the EKF uses (eqs 8-9, 16-18, 25-27).
//!
//! NN_f (input x_f = [e3 v_r w_r 1], L_f sigmoids, 3 outputs) estimates the increment
//! f − e = [h4 h2 h3] (docs/paper.md: with these inputs NN_f cannot represent f itself);
//! NN_G (input x_G = [e1 e2 1], L_G sigmoids, 6 outputs g11 g12 g21 g22 g31 g32) estimates G.
//! The overall weight vector is z = [v_f | v_G] (eq 18), a = 7 L_f + 9 L_G entries, and the
//! model is h(z) = e_{k−1} + f̂ + Ĝ u_{k−1} (eq 26 with the increment reading).

use nalgebra::{Matrix3x2, Vector2, Vector3};

use crate::paper::mlp::MlpShape;

/// Number of outputs of the measurement model (the error vector e).
pub const ERROR_DIM: usize = 3;

/// The pair of network shapes and where each network's weights sit in z.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ErrorModelNetworks {
    pub f: MlpShape,
    pub g: MlpShape,
}

/// Network outputs for one input: the increment estimate [h4 h2 h3] and Ĝ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelEstimate {
    pub f_increment: Vector3<f64>,
    pub g: Matrix3x2<f64>,
}

/// Hidden-layer outputs for one input, kept so that the outputs and the Jacobian share them.
#[derive(Debug, Clone)]
pub struct Activations {
    x_f: [f64; 4],
    x_g: [f64; 3],
    phi_f: Vec<f64>,
    phi_g: Vec<f64>,
}

impl ErrorModelNetworks {
    pub fn new(hidden_f: usize, hidden_g: usize) -> Self {
        ErrorModelNetworks {
            f: MlpShape {
                inputs: 4,
                hidden: hidden_f,
                outputs: 3,
            },
            g: MlpShape {
                inputs: 3,
                hidden: hidden_g,
                outputs: 6,
            },
        }
    }

    /// a, the length of z.
    pub fn weight_count(&self) -> usize {
        self.f.weight_count() + self.g.weight_count()
    }

    fn split<'a>(&self, z: &'a [f64]) -> (&'a [f64], &'a [f64]) {
        z.split_at(self.f.weight_count())
    }

    /// Buffers for [`Self::activate`], allocated once.
    pub fn activations_buffer(&self) -> Activations {
        Activations {
            x_f: [0.0; 4],
            x_g: [0.0; 3],
            phi_f: vec![0.0; self.f.hidden],
            phi_g: vec![0.0; self.g.hidden],
        }
    }

    /// Evaluates both hidden layers at inputs (8)-(9) built from e, v_r, w_r.
    pub fn activate(&self, z: &[f64], e: &Vector3<f64>, v_r: f64, w_r: f64, act: &mut Activations) {
        act.x_f = [e.z, v_r, w_r, 1.0];
        act.x_g = [e.x, e.y, 1.0];
        let (z_f, z_g) = self.split(z);
        self.f.activations(z_f, &act.x_f, &mut act.phi_f);
        self.g.activations(z_g, &act.x_g, &mut act.phi_g);
    }

    /// The activations [`Self::activate`] gives at `point`, bit for bit, where `point` equals
    /// the weights `centre` was computed at before index `from` (with the same inputs, as at the
    /// UKF's sigma points): the sigmoids that depend on weights before `from` alone are taken
    /// from `centre`, the others computed.
    pub fn activate_changed_from(
        &self,
        point: &[f64],
        from: usize,
        centre: &Activations,
        act: &mut Activations,
    ) {
        let (z_f, z_g) = self.split(point);
        let from_g = from.saturating_sub(self.f.weight_count());
        act.x_f = centre.x_f;
        act.x_g = centre.x_g;
        let (f, g) = (&self.f, &self.g);
        f.activations_changed_from(z_f, &act.x_f, from, &centre.phi_f, &mut act.phi_f);
        g.activations_changed_from(z_g, &act.x_g, from_g, &centre.phi_g, &mut act.phi_g);
    }

    /// The networks' estimates (14)-(15) from activations computed with the same z.
    pub fn estimate(&self, z: &[f64], act: &Activations) -> ModelEstimate {
        let (z_f, z_g) = self.split(z);
        let f = |o| self.f.output(z_f, &act.phi_f, o);
        let g = |o| self.g.output(z_g, &act.phi_g, o);
        ModelEstimate {
            f_increment: Vector3::new(f(0), f(1), f(2)),
            g: Matrix3x2::new(g(0), g(1), g(2), g(3), g(4), g(5)),
        }
    }

    /// Jacobian ∇ = ∂h/∂z of the model h = e + f̂ + Ĝu (eq 27: [∇_f ∇_Γ], eqs 19-24), written
    /// row-major into `jacobian` (3 rows of a).
    pub fn jacobian(&self, z: &[f64], act: &Activations, u: &Vector2<f64>, jacobian: &mut [f64]) {
        let (z_f, z_g) = self.split(z);
        let a = self.weight_count();
        let a_f = self.f.weight_count();
        for (j, row) in jacobian.chunks_exact_mut(a).take(ERROR_DIM).enumerate() {
            let (row_f, row_g) = row.split_at_mut(a_f);
            let mut unit = [0.0; 3];
            unit[j] = 1.0;
            self.f
                .combination_gradient(z_f, &act.x_f, &act.phi_f, &unit, row_f);
            let mut spread = [0.0; 6];
            spread[2 * j] = u.x;
            spread[2 * j + 1] = u.y;
            self.g
                .combination_gradient(z_g, &act.x_g, &act.phi_g, &spread, row_g);
        }
    }
}

impl ModelEstimate {
    /// The model's prediction of the next error, h = e + f̂ + Ĝu (eq 26, increment reading).
    pub fn predict(&self, e: &Vector3<f64>, u: &Vector2<f64>) -> Vector3<f64> {
        e + self.f_increment + self.g * u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_counts_the_weights_as_the_networks_do() {
        for (hidden_f, hidden_g) in [(18, 1), (1, 1), (412, 3)] {
            let config = crate::config::NetworkConfig {
                hidden_f,
                hidden_g,
                initial_weight_sigma: 0.01,
            };
            assert_eq!(
                config.weight_count(),
                ErrorModelNetworks::new(hidden_f, hidden_g).weight_count()
            );
        }
    }
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn prediction(
        nets: &ErrorModelNetworks,
        z: &[f64],
        e: &Vector3<f64>,
        v_r: f64,
        w_r: f64,
        u: &Vector2<f64>,
    ) -> Vector3<f64> {
        let mut act = nets.activations_buffer();
        nets.activate(z, e, v_r, w_r, &mut act);
        nets.estimate(z, &act).predict(e, u)
    }

    #[test]
    fn paper_sizes_give_a_of_135() {
        assert_eq!(ErrorModelNetworks::new(18, 1).weight_count(), 135);
    }

    /// Each Jacobian entry against central finite differences, at random points.
    #[test]
    fn jacobian_matches_central_finite_differences() {
        let nets = ErrorModelNetworks::new(18, 1);
        let a = nets.weight_count();
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        for _ in 0..20 {
            let z: Vec<f64> = (0..a).map(|_| uniform(&mut rng, -1.5, 1.5)).collect();
            let e = Vector3::new(
                uniform(&mut rng, -0.5, 0.5),
                uniform(&mut rng, -0.5, 0.5),
                uniform(&mut rng, -1.0, 1.0),
            );
            let (v_r, w_r) = (uniform(&mut rng, 0.3, 1.2), uniform(&mut rng, -1.0, 1.0));
            let u = Vector2::new(uniform(&mut rng, -1.0, 1.5), uniform(&mut rng, -1.0, 1.0));
            let mut act = nets.activations_buffer();
            nets.activate(&z, &e, v_r, w_r, &mut act);
            let mut jac = vec![0.0; 3 * a];
            nets.jacobian(&z, &act, &u, &mut jac);
            let step = 1e-5;
            let mut worst: f64 = 0.0;
            for col in 0..a {
                let mut plus = z.clone();
                plus[col] += step;
                let mut minus = z.clone();
                minus[col] -= step;
                let numeric = (prediction(&nets, &plus, &e, v_r, w_r, &u)
                    - prediction(&nets, &minus, &e, v_r, w_r, &u))
                    / (2.0 * step);
                for row in 0..3 {
                    let analytic = jac[row * a + col];
                    let scale = analytic.abs().max(numeric[row].abs()).max(1e-3);
                    worst = worst.max((analytic - numeric[row]).abs() / scale);
                }
            }
            assert!(worst < 1e-6, "worst relative error {worst}");
        }
    }

    /// At a point that equals the centre before index `from`, for every `from`, the activations
    /// are those the networks compute from scratch, bit for bit.
    #[test]
    fn activations_at_a_sigma_point_are_those_computed_from_scratch() {
        let nets = ErrorModelNetworks::new(18, 2);
        let a = nets.weight_count();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let centre: Vec<f64> = (0..a).map(|_| uniform(&mut rng, -1.5, 1.5)).collect();
        let e = Vector3::new(0.2, -0.1, 0.4);
        let (mut at_centre, mut reused, mut scratch) = (
            nets.activations_buffer(),
            nets.activations_buffer(),
            nets.activations_buffer(),
        );
        nets.activate(&centre, &e, 0.7, -0.3, &mut at_centre);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for from in 0..=a {
            let mut point = centre.clone();
            for w in &mut point[from..] {
                *w += uniform(&mut rng, -0.1, 0.1);
            }
            nets.activate_changed_from(&point, from, &at_centre, &mut reused);
            nets.activate(&point, &e, 0.7, -0.3, &mut scratch);
            assert_eq!(
                bits(&reused.phi_f),
                bits(&scratch.phi_f),
                "NN_f from {from}"
            );
            assert_eq!(
                bits(&reused.phi_g),
                bits(&scratch.phi_g),
                "NN_G from {from}"
            );
            assert_eq!((reused.x_f, reused.x_g), (scratch.x_f, scratch.x_g));
        }
    }

    #[test]
    fn zero_weights_estimate_nothing() {
        let nets = ErrorModelNetworks::new(18, 1);
        let z = vec![0.0; nets.weight_count()];
        let mut act = nets.activations_buffer();
        nets.activate(&z, &Vector3::new(0.1, 0.2, 0.3), 1.0, 0.5, &mut act);
        let estimate = nets.estimate(&z, &act);
        assert_eq!(estimate.f_increment, Vector3::zeros());
        assert_eq!(estimate.g, Matrix3x2::zeros());
    }
}
