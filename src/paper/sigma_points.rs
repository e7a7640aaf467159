//! The networks as the UKF's measurement model ([`SigmaModel`]): h(z) = e + f̂ + Ĝu at the
//! centre ẑ, then each pair of sigma points ẑ ± γS_j. Weights above row j are the centre's, so
//! a sigmoid whose parameters all sit above it keeps the centre's output and is not evaluated
//! again; everything else is computed as at a sigma point evaluated from scratch, so the
//! numbers are the same to the bit.

use nalgebra::{Matrix3x2, Vector2, Vector3};

use crate::paper::networks::{ErrorModelNetworks, ModelEstimate};
use crate::paper::ukf::SigmaModel;

/// Buffers of a [`NetworkSigmaModel`], allocated once per controller.
#[derive(Debug, Clone)]
pub struct SigmaScratch {
    centre: Point,
    plus: Point,
    minus: Point,
}

/// One point in weight space with the hidden outputs of NN_f and NN_G there.
#[derive(Debug, Clone)]
struct Point {
    z: Vec<f64>,
    phi_f: Vec<f64>,
    phi_g: Vec<f64>,
}

impl SigmaScratch {
    pub fn new(networks: &ErrorModelNetworks) -> Self {
        let point = Point {
            z: vec![0.0; networks.weight_count()],
            phi_f: vec![0.0; networks.f.hidden],
            phi_g: vec![0.0; networks.g.hidden],
        };
        SigmaScratch {
            centre: point.clone(),
            plus: point.clone(),
            minus: point,
        }
    }
}

/// h(x_k, u_k, ·) for the inputs of the coming update.
pub struct NetworkSigmaModel<'a> {
    networks: &'a ErrorModelNetworks,
    scratch: &'a mut SigmaScratch,
    inputs: Inputs,
}

/// What h takes besides the weights.
struct Inputs {
    e: Vector3<f64>,
    u: Vector2<f64>,
    x_f: [f64; 4],
    x_g: [f64; 3],
}

impl<'a> NetworkSigmaModel<'a> {
    pub fn new(
        networks: &'a ErrorModelNetworks,
        scratch: &'a mut SigmaScratch,
        (e, v_r, w_r, u): (Vector3<f64>, f64, f64, Vector2<f64>),
    ) -> Self {
        let (x_f, x_g) = ErrorModelNetworks::inputs(&e, v_r, w_r);
        NetworkSigmaModel {
            networks,
            scratch,
            inputs: Inputs { e, u, x_f, x_g },
        }
    }
}

impl Inputs {
    /// h at `point`, whose hidden outputs are already right for the sigmoids that depend only
    /// on weights below index `first`: the others are evaluated.
    fn evaluate(&self, nets: &ErrorModelNetworks, point: &mut Point, first: usize) -> Vector3<f64> {
        let (z_f, z_g) = nets.split(&point.z);
        let from_f = nets.f.first_sigmoid_at_or_after(first);
        let from_g = nets
            .g
            .first_sigmoid_at_or_after(first.saturating_sub(z_f.len()));
        nets.f
            .activations_from(z_f, &self.x_f, &mut point.phi_f, from_f);
        nets.g
            .activations_from(z_g, &self.x_g, &mut point.phi_g, from_g);
        let f = |o| nets.f.output(z_f, &point.phi_f, o);
        let g = |o| nets.g.output(z_g, &point.phi_g, o);
        let estimate = ModelEstimate {
            f_increment: Vector3::new(f(0), f(1), f(2)),
            g: Matrix3x2::new(g(0), g(1), g(2), g(3), g(4), g(5)),
        };
        estimate.predict(&self.e, &self.u)
    }
}

impl SigmaModel for NetworkSigmaModel<'_> {
    fn centre(&mut self, z: &[f64]) -> Vector3<f64> {
        let SigmaScratch {
            centre,
            plus,
            minus,
        } = &mut *self.scratch;
        for point in [&mut *centre, plus, minus] {
            point.z.copy_from_slice(z);
        }
        self.inputs.evaluate(self.networks, centre, 0)
    }

    fn pair(&mut self, first: usize, column: &[f64], scale: f64) -> (Vector3<f64>, Vector3<f64>) {
        let SigmaScratch {
            centre,
            plus,
            minus,
        } = &mut *self.scratch;
        let at = |point: &mut Point, sign: f64| {
            for ((x, z), s) in point.z[first..]
                .iter_mut()
                .zip(&centre.z[first..])
                .zip(column)
            {
                *x = z + sign * (scale * s);
            }
            point.phi_f.copy_from_slice(&centre.phi_f);
            point.phi_g.copy_from_slice(&centre.phi_g);
            let y = self.inputs.evaluate(self.networks, point, first);
            // Back to the centre, so the next pair's points differ from it from its row on only.
            point.z[first..].copy_from_slice(&centre.z[first..]);
            y
        };
        (at(plus, 1.0), at(minus, -1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper::ukf::Pointwise;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// Every pair against the two points built in full and evaluated from scratch, with
    /// directions that start on every row: the same to the bit.
    #[test]
    fn pairs_equal_the_points_evaluated_from_scratch() {
        let nets = ErrorModelNetworks::new(18, 1);
        let a = nets.weight_count();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let inputs = (
            Vector3::new(0.2, -0.1, 0.4),
            0.9,
            -0.3,
            Vector2::new(1.1, -0.6),
        );
        let z: Vec<f64> = (0..a).map(|_| normal.sample(&mut rng)).collect();
        let mut scratch = SigmaScratch::new(&nets);
        let mut fast = NetworkSigmaModel::new(&nets, &mut scratch, inputs);
        let (e, v_r, w_r, u) = inputs;
        let mut act = nets.activations_buffer();
        let mut slow = Pointwise::new(|w: &[f64]| {
            nets.activate(w, &e, v_r, w_r, &mut act);
            nets.estimate(w, &act).predict(&e, &u)
        });
        assert_eq!(
            fast.centre(&z),
            slow.centre(&z),
            "the centre is bit-identical"
        );
        for first in 0..a {
            let column: Vec<f64> = (first..a).map(|_| normal.sample(&mut rng)).collect();
            let fast = fast.pair(first, &column, 0.37);
            assert_eq!(
                fast,
                slow.pair(first, &column, 0.37),
                "direction from row {first}"
            );
        }
    }
}
