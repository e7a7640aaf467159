//! Sigmoidal multilayer perceptron with one hidden layer, linear outputs and no output bias
//! (eqs 10-15), with its analytical gradient with respect to its own weights (eqs 21-24).
//!
//! The weights live in a flat slice laid out as in (16)-(17): first the output weight vectors
//! w_1 … w_m (each of length L, the number of sigmoids), then the sigmoid parameter vectors
//! s_1 … s_L (each as long as the input, bias input included).

/// Dimensions of one network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MlpShape {
    pub inputs: usize,
    pub hidden: usize,
    pub outputs: usize,
}

impl MlpShape {
    /// Length of the network's weight vector: L·(m + n).
    pub fn weight_count(&self) -> usize {
        self.hidden * (self.outputs + self.inputs)
    }

    fn output_weights<'a>(&self, weights: &'a [f64], output: usize) -> &'a [f64] {
        &weights[output * self.hidden..(output + 1) * self.hidden]
    }

    /// Hidden-layer outputs φ_i = σ(s_iᵀ x), eqs (10)-(11), with σ(a) = 1 / (1 + exp(−a)) the
    /// logistic sigmoid.
    pub fn activations(&self, weights: &[f64], x: &[f64], phi: &mut [f64]) {
        self.activations_from(weights, x, phi, 0);
    }

    /// The hidden-layer outputs at `weights` that equal, before index `from`, the weights
    /// `unchanged` was computed at (with the same input `x`): the sigmoids whose parameters all
    /// sit before `from` are copied from `unchanged`, the others computed. The same numbers as
    /// [`Self::activations`], bit for bit.
    pub fn activations_changed_from(
        &self,
        weights: &[f64],
        x: &[f64],
        from: usize,
        unchanged: &[f64],
        phi: &mut [f64],
    ) {
        let first = self.first_sigmoid_from(from);
        phi[..first].copy_from_slice(&unchanged[..first]);
        self.activations_from(weights, x, phi, first);
    }

    /// The hidden-layer outputs φ_i of [`Self::activations`] for i ≥ `first` only; the others
    /// are left as they are.
    fn activations_from(&self, weights: &[f64], x: &[f64], phi: &mut [f64], first: usize) {
        debug_assert_eq!(x.len(), self.inputs);
        let params = &weights[self.outputs * self.hidden + first * self.inputs..];
        let phi = &mut phi[first..self.hidden];
        // σ(s_iᵀx) in three sweeps (the argument a, then exp(−a), then 1 / (1 + exp(−a))), so
        // that the calls of exp do not wait on each other's divisions.
        for (phi_i, s) in phi.iter_mut().zip(params.chunks_exact(self.inputs)) {
            *phi_i = s.iter().zip(x).map(|(s, x)| s * x).sum();
        }
        for phi_i in phi.iter_mut() {
            *phi_i = (-*phi_i).exp();
        }
        for phi_i in phi.iter_mut() {
            *phi_i = 1.0 / (1.0 + *phi_i);
        }
    }

    /// The first sigmoid whose parameters hold weight `from` or a later one (`hidden` if none
    /// does): the φ_i before it depend on the weights before `from` only.
    fn first_sigmoid_from(&self, from: usize) -> usize {
        let into_params = from.saturating_sub(self.outputs * self.hidden);
        (into_params / self.inputs).min(self.hidden)
    }

    /// Network output y_o = w_oᵀ φ, eqs (14)-(15).
    pub fn output(&self, weights: &[f64], phi: &[f64], output: usize) -> f64 {
        self.output_weights(weights, output)
            .iter()
            .zip(phi)
            .map(|(w, p)| w * p)
            .sum()
    }

    /// Gradient of the combination cᵀy of the outputs with respect to the weights, written to
    /// `grad` (same layout as the weights). With c a unit vector this is one row of (21)-(22);
    /// with c = u spread over a row of G it is one row of (23)-(24):
    /// ∂(cᵀy)/∂w_o = c_o φ and ∂(cᵀy)/∂s_i = (Σ_o c_o w_o,i) φ_i (1 − φ_i) xᵀ.
    pub fn combination_gradient(
        &self,
        weights: &[f64],
        x: &[f64],
        phi: &[f64],
        c: &[f64],
        grad: &mut [f64],
    ) {
        let (grad_w, grad_s) = grad.split_at_mut(self.outputs * self.hidden);
        for (o, block) in grad_w.chunks_exact_mut(self.hidden).enumerate() {
            for (g, p) in block.iter_mut().zip(phi) {
                *g = c[o] * p;
            }
        }
        for (i, block) in grad_s.chunks_exact_mut(self.inputs).enumerate() {
            let mixed: f64 = (0..self.outputs)
                .map(|o| c[o] * weights[o * self.hidden + i])
                .sum();
            let slope = mixed * phi[i] * (1.0 - phi[i]);
            for (g, x) in block.iter_mut().zip(x) {
                *g = slope * x;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One sigmoid with parameters [a, 0] at the input [1, 0]: φ = σ(a).
    fn sigmoid(a: f64) -> f64 {
        let shape = MlpShape {
            inputs: 2,
            hidden: 1,
            outputs: 1,
        };
        let mut phi = [0.0];
        shape.activations(&[0.0, a, 0.0], &[1.0, 0.0], &mut phi);
        phi[0]
    }

    #[test]
    fn the_sigmoids_have_the_textbook_values() {
        assert_eq!(sigmoid(0.0), 0.5);
        assert!((sigmoid(2.0) - 0.880_797_077_977_882_3).abs() < 1e-15);
        assert!((sigmoid(-2.0) + sigmoid(2.0) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn output_of_a_hand_built_network() {
        // 2 inputs, 2 sigmoids, 1 output: y = 1·σ(0) + 2·σ(x0 + x1).
        let shape = MlpShape {
            inputs: 2,
            hidden: 2,
            outputs: 1,
        };
        let weights = [1.0, 2.0, /* s_1 */ 0.0, 0.0, /* s_2 */ 1.0, 1.0];
        let x = [0.5, 1.5];
        let mut phi = [0.0; 2];
        shape.activations(&weights, &x, &mut phi);
        let expected = 0.5 + 2.0 * 0.880_797_077_977_882_3;
        assert!((shape.output(&weights, &phi, 0) - expected).abs() < 1e-15);
    }
}
