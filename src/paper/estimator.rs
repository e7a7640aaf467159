//! The adaptive controller's weight estimator: the paper's EKF ([`crate::paper::ekf`]) or the
//! square-root UKF ([`crate::paper::ukf`]), chosen by `controller.estimator`. Both take the same
//! innovation (e_k minus the networks' plain prediction), report the same faults, and split their
//! work the same way: [`WeightEstimator::prepare`] after the command has gone out, a short
//! [`WeightEstimator::update`] when e_k arrives.

use std::collections::BTreeMap;

use nalgebra::{Vector2, Vector3};

use crate::config::{ControllerConfig, EstimatorKind};
use crate::paper::ekf::{EkfFault, WeightEkf};
use crate::paper::networks::{Activations, ErrorModelNetworks};
use crate::paper::ukf::{SigmaModel, WeightUkf};

/// The inputs of the coming update's measurement model h(x_k, u_k, z): e_k, v_r, w_r and u_k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelInputs {
    pub e: Vector3<f64>,
    pub v_r: f64,
    pub w_r: f64,
    pub u: Vector2<f64>,
}

#[derive(Debug, Clone)]
pub enum WeightEstimator {
    Ekf(WeightEkf),
    Ukf(WeightUkf),
}

impl WeightEstimator {
    /// The estimator `config` asks for, starting from the weights `z0`.
    pub fn new(z0: Vec<f64>, config: &ControllerConfig) -> Self {
        match config.estimator {
            EstimatorKind::Ekf => {
                let e = &config.ekf;
                WeightEstimator::Ekf(
                    WeightEkf::new(z0, e.p0, e.measurement_noise_variance)
                        .with_process_noise(e.process_noise),
                )
            }
            EstimatorKind::Ukf => WeightEstimator::Ukf(WeightUkf::new(z0, config.ukf.clone())),
        }
    }

    pub fn weights(&self) -> &[f64] {
        match self {
            WeightEstimator::Ekf(f) => f.weights(),
            WeightEstimator::Ukf(f) => f.weights(),
        }
    }

    pub fn weight_count(&self) -> usize {
        self.weights().len()
    }

    /// Mean of diag(P) after the last update.
    pub fn mean_diag(&self) -> f64 {
        match self {
            WeightEstimator::Ekf(f) => f.mean_diag(),
            WeightEstimator::Ukf(f) => f.mean_diag(),
        }
    }

    /// The deferred work for the next update, whose model is h(x_k, u_k, ·): the EKF's Jacobian
    /// and pass over P, or the UKF's sigma points (`scratch` holds their activations).
    /// `activations` are the networks' at these inputs and the current weights: the Jacobian's,
    /// and the centre of the sigma points.
    pub fn prepare(
        &mut self,
        networks: &ErrorModelNetworks,
        activations: &Activations,
        scratch: &mut Activations,
        inputs: &ModelInputs,
    ) {
        self.prepare_with(networks, activations, scratch, inputs, true);
    }

    /// The same deferred work once more, before the update it prepares, for other inputs (the
    /// command the plant applied instead of the one predicted); the tick's time update is not
    /// repeated.
    pub fn prepare_again(
        &mut self,
        networks: &ErrorModelNetworks,
        activations: &Activations,
        scratch: &mut Activations,
        inputs: &ModelInputs,
    ) {
        self.prepare_with(networks, activations, scratch, inputs, false);
    }

    fn prepare_with(
        &mut self,
        networks: &ErrorModelNetworks,
        activations: &Activations,
        scratch: &mut Activations,
        inputs: &ModelInputs,
        first: bool,
    ) {
        match self {
            WeightEstimator::Ekf(ekf) => {
                let fill = |z: &[f64], jacobian: &mut [f64]| {
                    networks.jacobian(z, activations, &inputs.u, jacobian)
                };
                match first {
                    true => ekf.prepare(fill),
                    false => ekf.prepare_again(fill),
                }
            }
            WeightEstimator::Ukf(ukf) => {
                let h = NetworksAtSigmaPoints {
                    networks,
                    inputs,
                    centre: activations,
                    point: scratch,
                };
                match first {
                    true => ukf.prepare(h),
                    false => ukf.prepare_again(h),
                }
            }
        }
    }

    /// `ticks` ticks passed with neither a measurement nor a prepare (a gap in the loop): the
    /// weights' time update z_{k+1} = z_k + w_k still ran over each (it adds Q·ticks to the
    /// next one; with the paper's Q = 0 nothing changes).
    pub fn skip_ticks(&mut self, ticks: u64) {
        match self {
            WeightEstimator::Ekf(f) => f.skip_ticks(ticks),
            WeightEstimator::Ukf(f) => f.skip_ticks(ticks),
        }
    }

    /// The measurement update with `plain_innovation` = e_k − h(x_{k−1}, u_{k−1}, ẑ_k).
    pub fn update(&mut self, plain_innovation: &Vector3<f64>) -> Result<(), EkfFault> {
        match self {
            WeightEstimator::Ekf(f) => f.update(plain_innovation),
            WeightEstimator::Ukf(f) => f.update(plain_innovation),
        }
    }

    /// Reads the next update's data into the caches, changing nothing (see
    /// [`WeightEkf::touch_update_data`]).
    pub fn touch_update_data(&self) -> f64 {
        match self {
            WeightEstimator::Ekf(f) => f.touch_update_data(),
            WeightEstimator::Ukf(f) => f.touch_update_data(),
        }
    }

    /// Length of a checkpoint: the weights, then P's upper triangle (EKF) or S's lower
    /// triangle column by column (UKF); the same length for both.
    pub fn checkpoint_len(&self) -> usize {
        match self {
            WeightEstimator::Ekf(f) => f.checkpoint_len(),
            WeightEstimator::Ukf(f) => f.checkpoint_len(),
        }
    }

    pub fn write_checkpoint(&mut self, out: &mut [f64]) {
        match self {
            WeightEstimator::Ekf(f) => f.write_checkpoint(out),
            WeightEstimator::Ukf(f) => f.write_checkpoint(out),
        }
    }

    pub fn restore_checkpoint(&mut self, data: &[f64]) -> Result<(), String> {
        match self {
            WeightEstimator::Ekf(f) => f.restore_checkpoint(data),
            WeightEstimator::Ukf(f) => f.restore_checkpoint(data),
        }
    }
}

/// The model h(x_k, u_k, ·) of the coming update at the UKF's sigma points: the networks'
/// prediction. At the centre ẑ it reads the activations the step computed there; at a point it
/// takes from them the sigmoids the point leaves as they were.
struct NetworksAtSigmaPoints<'a> {
    networks: &'a ErrorModelNetworks,
    inputs: &'a ModelInputs,
    /// The activations at the inputs and ẑ.
    centre: &'a Activations,
    point: &'a mut Activations,
}

impl NetworksAtSigmaPoints<'_> {
    fn predict(&self, z: &[f64], act: &Activations) -> Vector3<f64> {
        let i = self.inputs;
        self.networks.estimate(z, act).predict(&i.e, &i.u)
    }
}

impl SigmaModel for NetworksAtSigmaPoints<'_> {
    fn at_centre(&mut self, centre: &[f64]) -> Vector3<f64> {
        self.predict(centre, self.centre)
    }

    fn at_point(&mut self, point: &[f64], from: usize) -> Vector3<f64> {
        self.networks
            .activate_changed_from(point, from, self.centre, self.point);
        self.predict(point, self.point)
    }
}

/// The estimator's name and tuning as `summary.json` reports them.
pub fn describe(config: &ControllerConfig) -> (&'static str, BTreeMap<&'static str, f64>) {
    let kind = config.estimator;
    // What both have: P0, R and Q.
    let shared = |p0, r, q| {
        BTreeMap::from([
            ("p0", p0),
            ("measurement_noise_variance", r),
            ("process_noise", q),
        ])
    };
    let parameters = match kind {
        EstimatorKind::Ekf => {
            let e = &config.ekf;
            shared(e.p0, e.measurement_noise_variance, e.process_noise)
        }
        EstimatorKind::Ukf => {
            let u = &config.ukf;
            let mut parameters = shared(u.p0, u.measurement_noise_variance, u.process_noise);
            parameters.extend([
                ("alpha", u.alpha),
                ("beta", u.beta),
                ("kappa", u.kappa),
                (
                    "innovation_about_sigma_mean",
                    f64::from(u8::from(u.innovation_about_sigma_mean)),
                ),
            ]);
            parameters
        }
    };
    (kind.as_str(), parameters)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::UkfConfig;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Uniform};

    /// The networks at the sigma points skip the sigmoids a point leaves as they were: the
    /// filter they drive is the filter of the plain model h, bit for bit, tick after tick.
    #[test]
    fn the_ukf_reusing_the_centres_sigmoids_is_the_ukf_of_the_plain_model() {
        let networks = ErrorModelNetworks::new(18, 1);
        let a = networks.weight_count();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let spread = Uniform::new(-0.5, 0.5).unwrap();
        let z0: Vec<f64> = (0..a).map(|_| spread.sample(&mut rng)).collect();
        let mut reusing = WeightUkf::new(z0.clone(), UkfConfig::default());
        let mut plain = WeightUkf::new(z0, UkfConfig::default());
        let (mut centre, mut point) =
            (networks.activations_buffer(), networks.activations_buffer());
        let mut act = networks.activations_buffer();
        for tick in 0..20 {
            let v = |rng: &mut ChaCha8Rng| spread.sample(rng);
            let inputs = ModelInputs {
                e: Vector3::new(v(&mut rng), v(&mut rng), v(&mut rng)),
                v_r: 0.5 + v(&mut rng),
                w_r: v(&mut rng),
                u: Vector2::new(1.0 + v(&mut rng), v(&mut rng)),
            };
            let (e, v_r, w_r) = (&inputs.e, inputs.v_r, inputs.w_r);
            networks.activate(reusing.weights(), e, v_r, w_r, &mut centre);
            reusing.prepare(NetworksAtSigmaPoints {
                networks: &networks,
                inputs: &inputs,
                centre: &centre,
                point: &mut point,
            });
            plain.prepare(|z: &[f64]| {
                networks.activate(z, &inputs.e, inputs.v_r, inputs.w_r, &mut act);
                networks.estimate(z, &act).predict(&inputs.e, &inputs.u)
            });
            let innovation = Vector3::new(v(&mut rng), v(&mut rng), v(&mut rng)) * 0.1;
            assert_eq!(reusing.update(&innovation), plain.update(&innovation));
            let bits = |f: &WeightUkf| f.weights().iter().map(|w| w.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&reusing), bits(&plain), "weights at tick {tick}");
            assert_eq!(reusing.mean_diag().to_bits(), plain.mean_diag().to_bits());
        }
        assert_ne!(reusing.weights()[0], 0.0);
    }
}
