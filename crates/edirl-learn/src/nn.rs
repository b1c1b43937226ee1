//! Small multilayer perceptrons on the CPU: f32, batch-major (`[batch, features]`, row-major), single-threaded
//! `matrixmultiply::sgemm`, an explicit forward pass that records activations on a [`Tape`], an explicit backward
//! pass, and [`Adam`].
//!
//! Parameters of an [`Mlp`] live in one flat `Vec<f32>`; gradients use the same layout, so the optimiser and
//! (de)serialisation see a single slice. For layer `l` with `n_in = sizes[l]` and `n_out = sizes[l + 1]` the slice
//! holds the weight `W_l` as `[n_in, n_out]` row-major, then the bias `b_l` (`n_out`), and the layer computes
//! `y = act(x W_l + b_l)`. Hidden layers use the network's [`Activation`]; the output layer is the identity.
//!
//! Saved format: JSON `{"sizes": [..], "activation": "Tanh" | "Relu" | "Identity", "params": [..]}`, validated on
//! load (the parameter count must match the sizes).

use std::path::Path;

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Errors from building, loading or feeding a network.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error("shape mismatch: expected layer sizes {expected:?}, found {found:?}")]
    ShapeMismatch { expected: Vec<usize>, found: Vec<usize> },
    #[error("parameter count mismatch: layer sizes need {expected} parameters, found {found}")]
    ParamCount { expected: usize, found: usize },
    #[error("a network needs at least an input and an output size, all non-zero; got {0:?}")]
    BadSizes(Vec<usize>),
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
    #[error("JSON error: {0}")]
    Json(#[from] serde_json::Error),
}

/// Hidden-layer non-linearity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    /// [`fast_tanh`], a clamped rational approximation.
    Tanh,
    Relu,
    Identity,
}

impl Activation {
    fn apply(self, z: &mut [f32]) {
        match self {
            Activation::Tanh => z.iter_mut().for_each(|v| *v = fast_tanh(*v)),
            Activation::Relu => z.iter_mut().for_each(|v| *v = v.max(0.0)),
            Activation::Identity => {}
        }
    }

    /// Multiplies `grad` in place by the derivative, expressed through the activation's output `y`.
    fn backprop(self, y: &[f32], grad: &mut [f32]) {
        match self {
            Activation::Tanh => grad.iter_mut().zip(y).for_each(|(g, &y)| *g *= 1.0 - y * y),
            Activation::Relu => grad.iter_mut().zip(y).for_each(|(g, &y)| *g = if y > 0.0 { *g } else { 0.0 }),
            Activation::Identity => {}
        }
    }
}

/// Maximum absolute error of [`fast_tanh`] against `f64::tanh` over all of f32, as checked by the tests.
pub const FAST_TANH_MAX_ABS_ERROR: f32 = 1e-6;

/// tanh as a clamped rational function (the [13/6] minimax form used by Eigen's `ptanh_float`). Branch-free
/// (clamp, polynomials, one division), so loops over slices vectorise. Max abs error about 3e-7 (bound
/// [`FAST_TANH_MAX_ABS_ERROR`]); saturates to exactly ±1 beyond |x| = 7.9053. The derivative used by backward is
/// `1 - y²` of the approximate output, which the gradient checks accept.
#[inline]
pub fn fast_tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const A1: f32 = 4.893_524_6e-3;
    const A3: f32 = 6.372_619_3e-4;
    const A5: f32 = 1.485_722_4e-5;
    const A7: f32 = 5.122_297e-8;
    const A9: f32 = -8.604_672e-11;
    const A11: f32 = 2.000_188e-13;
    const A13: f32 = -2.760_768_5e-16;
    const B0: f32 = 4.893_525e-3;
    const B2: f32 = 2.268_434_7e-3;
    const B4: f32 = 1.185_347_1e-4;
    const B6: f32 = 1.198_258_4e-6;
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let p = ((((((A13 * x2 + A11) * x2 + A9) * x2 + A7) * x2 + A5) * x2 + A3) * x2 + A1) * x;
    let q = ((B6 * x2 + B4) * x2 + B2) * x2 + B0;
    p / q
}

/// `C = alpha * A B + beta * C` for row/column strides; a thin safe wrapper that checks the buffer extents.
#[allow(clippy::too_many_arguments)]
fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    (rsa, csa): (usize, usize),
    b: &[f32],
    (rsb, csb): (usize, usize),
    beta: f32,
    c: &mut [f32],
) {
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    if m == 0 || n == 0 {
        return;
    }
    assert!(c.len() >= m * n, "gemm: C too small");
    if k == 0 {
        c[..m * n].iter_mut().for_each(|v| *v *= beta);
        return;
    }
    assert!(a.len() > last(m, k, rsa, csa), "gemm: A too small");
    assert!(b.len() > last(k, n, rsb, csb), "gemm: B too small");
    // SAFETY: the extents of A, B and C were checked above; C (row-major, stride n) has no aliasing elements and
    // does not overlap A or B (distinct borrows).
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa as isize,
            csa as isize,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            beta,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// Gains for orthogonal initialisation (as in SB3 / CleanRL: `sqrt(2)` for hidden layers, a small gain such as
/// 0.01 for a policy-mean head, 1 for a value head). Biases start at zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Init {
    pub hidden_gain: f32,
    pub output_gain: f32,
}

impl Default for Init {
    fn default() -> Self {
        Init { hidden_gain: std::f32::consts::SQRT_2, output_gain: 1.0 }
    }
}

/// A `rows x cols` row-major matrix with orthonormal columns (rows >= cols) or rows (rows < cols), times `gain`:
/// Gram-Schmidt (in f64) on a Gaussian matrix, i.e. QR with a positive diagonal, which is Haar-distributed.
fn orthogonal<R: Rng>(rows: usize, cols: usize, gain: f32, rng: &mut R) -> Vec<f32> {
    let (r, c) = (rows.max(cols), rows.min(cols));
    // q holds c column vectors of length r.
    let mut q: Vec<Vec<f64>> = (0..c).map(|_| (0..r).map(|_| rng.sample(StandardNormal)).collect()).collect();
    for j in 0..c {
        for _pass in 0..2 {
            for i in 0..j {
                let dot: f64 = q[j].iter().zip(&q[i]).map(|(a, b)| a * b).sum();
                let qi = q[i].clone();
                q[j].iter_mut().zip(&qi).for_each(|(a, b)| *a -= dot * b);
            }
        }
        let norm = q[j].iter().map(|a| a * a).sum::<f64>().sqrt();
        q[j].iter_mut().for_each(|a| *a /= norm);
    }
    let mut w = vec![0.0f32; rows * cols];
    for (j, col) in q.iter().enumerate() {
        for (i, &v) in col.iter().enumerate() {
            // rows >= cols: W[i][j] = q_j[i]; otherwise W = Q^T: W[j][i] = q_j[i].
            let idx = if rows >= cols { i * cols + j } else { j * cols + i };
            w[idx] = gain * v as f32;
        }
    }
    w
}

/// A fully connected network; see the module docs for the parameter layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MlpRecord")]
pub struct Mlp {
    sizes: Vec<usize>,
    activation: Activation,
    params: Vec<f32>,
}

#[derive(Deserialize)]
struct MlpRecord {
    sizes: Vec<usize>,
    activation: Activation,
    params: Vec<f32>,
}

impl TryFrom<MlpRecord> for Mlp {
    type Error = NnError;
    fn try_from(r: MlpRecord) -> Result<Self, NnError> {
        let expected = param_count(&r.sizes)?;
        if r.params.len() != expected {
            return Err(NnError::ParamCount { expected, found: r.params.len() });
        }
        Ok(Mlp { sizes: r.sizes, activation: r.activation, params: r.params })
    }
}

fn param_count(sizes: &[usize]) -> Result<usize, NnError> {
    if sizes.len() < 2 || sizes.contains(&0) {
        return Err(NnError::BadSizes(sizes.to_vec()));
    }
    Ok(sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum())
}

/// Activations recorded by [`Mlp::forward`] for [`Mlp::backward`], plus scratch space; reuse one per network to
/// avoid allocation.
#[derive(Debug, Clone, Default)]
pub struct Tape {
    batch: usize,
    /// `acts[0]` is the input, `acts[l + 1]` the output of layer `l` (after its activation).
    acts: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_prev: Vec<f32>,
}

impl Tape {
    /// The network output of the last forward pass, `[batch, out]`.
    pub fn output(&self) -> &[f32] {
        self.acts.last().map(|v| v.as_slice()).unwrap_or(&[])
    }
}

impl Mlp {
    /// A network with orthogonal initialisation and the default gains ([`Init::default`]), seeded.
    pub fn new(sizes: &[usize], activation: Activation, seed: u64) -> Self {
        Self::with_init(sizes, activation, seed, Init::default())
    }

    /// A network with orthogonal initialisation (gains from `init`), zero biases, seeded. Panics on invalid sizes.
    pub fn with_init(sizes: &[usize], activation: Activation, seed: u64, init: Init) -> Self {
        let n = param_count(sizes).unwrap_or_else(|e| panic!("{e}"));
        let mut rng = edirl_core::seed::rng(seed, 0x004d_4c50_494e_4954);
        let mut params = Vec::with_capacity(n);
        let n_layers = sizes.len() - 1;
        for (l, w) in sizes.windows(2).enumerate() {
            let gain = if l + 1 == n_layers { init.output_gain } else { init.hidden_gain };
            params.extend(orthogonal(w[0], w[1], gain, &mut rng));
            params.resize(params.len() + w[1], 0.0);
        }
        Mlp { sizes: sizes.to_vec(), activation, params }
    }

    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }
    pub fn activation(&self) -> Activation {
        self.activation
    }
    pub fn input_size(&self) -> usize {
        self.sizes[0]
    }
    pub fn output_size(&self) -> usize {
        *self.sizes.last().unwrap()
    }
    pub fn num_params(&self) -> usize {
        self.params.len()
    }
    pub fn params(&self) -> &[f32] {
        &self.params
    }
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Replaces all parameters; errors if the count differs.
    pub fn set_params(&mut self, params: &[f32]) -> Result<(), NnError> {
        if params.len() != self.params.len() {
            return Err(NnError::ParamCount { expected: self.params.len(), found: params.len() });
        }
        self.params.copy_from_slice(params);
        Ok(())
    }

    /// Copies parameters from a network of identical shape and activation.
    pub fn load_from(&mut self, other: &Mlp) -> Result<(), NnError> {
        if other.sizes != self.sizes {
            return Err(NnError::ShapeMismatch { expected: self.sizes.clone(), found: other.sizes.clone() });
        }
        self.activation = other.activation;
        self.set_params(&other.params)
    }

    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<(), NnError> {
        std::fs::write(path, serde_json::to_vec(self)?)?;
        Ok(())
    }

    /// Loads a saved network, validating the parameter count against its sizes.
    pub fn load_json(path: impl AsRef<Path>) -> Result<Mlp, NnError> {
        Ok(serde_json::from_slice(&std::fs::read(path)?)?)
    }

    /// Loads a saved network into `self`, failing with [`NnError::ShapeMismatch`] if its sizes differ.
    pub fn load_params_json(&mut self, path: impl AsRef<Path>) -> Result<(), NnError> {
        let other = Mlp::load_json(path)?;
        self.load_from(&other)
    }

    /// Offsets of layer `l`'s weight and bias in the flat parameter vector.
    fn layer_offsets(&self, l: usize) -> (usize, usize) {
        let w_off: usize = self.sizes.windows(2).take(l).map(|w| w[0] * w[1] + w[1]).sum();
        (w_off, w_off + self.sizes[l] * self.sizes[l + 1])
    }

    /// Weight of layer `l`, `[n_in, n_out]` row-major.
    pub fn weight(&self, l: usize) -> &[f32] {
        let (w, b) = self.layer_offsets(l);
        &self.params[w..b]
    }
    /// Bias of layer `l`.
    pub fn bias(&self, l: usize) -> &[f32] {
        let (_, b) = self.layer_offsets(l);
        &self.params[b..b + self.sizes[l + 1]]
    }

    /// One layer: `out = act(x W + b)`.
    fn layer_forward(&self, l: usize, x: &[f32], batch: usize, out: &mut Vec<f32>) {
        let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
        let (w_off, b_off) = self.layer_offsets(l);
        let bias = &self.params[b_off..b_off + n_out];
        out.clear();
        for _ in 0..batch {
            out.extend_from_slice(bias);
        }
        gemm(batch, n_in, n_out, x, (n_in, 1), &self.params[w_off..b_off], (n_out, 1), 1.0, out);
        if l + 1 < self.sizes.len() - 1 {
            self.activation.apply(out);
        }
    }

    /// Forward pass recording activations on `tape`; returns the output `[batch, out]`.
    pub fn forward<'t>(&self, x: &[f32], batch: usize, tape: &'t mut Tape) -> &'t [f32] {
        assert_eq!(x.len(), batch * self.input_size(), "forward: input is not [batch, {}]", self.input_size());
        let n_layers = self.sizes.len() - 1;
        tape.acts.resize_with(n_layers + 1, Vec::new);
        tape.batch = batch;
        tape.acts[0].clear();
        tape.acts[0].extend_from_slice(x);
        for l in 0..n_layers {
            let (prev, rest) = tape.acts.split_at_mut(l + 1);
            self.layer_forward(l, &prev[l], batch, &mut rest[0]);
        }
        tape.output()
    }

    /// Forward pass without keeping a tape (allocates the output).
    pub fn predict(&self, x: &[f32], batch: usize) -> Vec<f32> {
        assert_eq!(x.len(), batch * self.input_size(), "predict: input is not [batch, {}]", self.input_size());
        let mut cur = x.to_vec();
        let mut next = Vec::new();
        for l in 0..self.sizes.len() - 1 {
            self.layer_forward(l, &cur, batch, &mut next);
            std::mem::swap(&mut cur, &mut next);
        }
        cur
    }

    /// Backward pass for the last [`Mlp::forward`] on `tape`: given `dL/d output` (`[batch, out]`), writes
    /// `dL/d params` into `grads` (overwritten, same layout as [`Mlp::params`]) and, if asked, `dL/d input`
    /// (`[batch, in]`) into `grad_input`.
    pub fn backward_into(
        &self,
        tape: &mut Tape,
        grad_output: &[f32],
        grads: &mut [f32],
        grad_input: Option<&mut [f32]>,
    ) {
        let batch = tape.batch;
        let n_layers = self.sizes.len() - 1;
        assert_eq!(tape.acts.len(), n_layers + 1, "backward: tape does not come from this network");
        assert_eq!(grad_output.len(), batch * self.output_size(), "backward: grad_output shape");
        assert_eq!(grads.len(), self.params.len(), "backward: grads length");
        let Tape { acts, delta, delta_prev, .. } = tape;
        delta.clear();
        delta.extend_from_slice(grad_output);
        let want_input = grad_input.is_some();
        for l in (0..n_layers).rev() {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let (w_off, b_off) = self.layer_offsets(l);
            let x = &acts[l];
            // dW = x^T delta: [n_in, batch] x [batch, n_out].
            gemm(n_in, batch, n_out, x, (1, n_in), delta, (n_out, 1), 0.0, &mut grads[w_off..b_off]);
            // db = column sums of delta.
            let db = &mut grads[b_off..b_off + n_out];
            db.iter_mut().for_each(|v| *v = 0.0);
            for row in delta.chunks_exact(n_out) {
                db.iter_mut().zip(row).for_each(|(d, &g)| *d += g);
            }
            if l > 0 || want_input {
                // dx = delta W^T: [batch, n_out] x [n_out, n_in].
                delta_prev.resize(batch * n_in, 0.0);
                gemm(batch, n_out, n_in, delta, (n_out, 1), &self.params[w_off..b_off], (1, n_out), 0.0, delta_prev);
                if l > 0 {
                    self.activation.backprop(x, delta_prev);
                }
                std::mem::swap(delta, delta_prev);
            }
        }
        if let Some(gi) = grad_input {
            gi.copy_from_slice(delta);
        }
    }

    /// [`Mlp::backward_into`] returning freshly allocated `(dL/d params, dL/d input)`.
    pub fn backward(&self, tape: &mut Tape, grad_output: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let mut grads = vec![0.0; self.params.len()];
        let mut gi = vec![0.0; tape.batch * self.input_size()];
        self.backward_into(tape, grad_output, &mut grads, Some(&mut gi));
        (grads, gi)
    }
}

/// Adam (Kingma & Ba) with bias correction in PyTorch's form, optional global gradient-norm clipping (PyTorch's
/// `clip_grad_norm_`: scale by `max / (norm + 1e-6)` when `norm > max`), and a public learning rate for schedules.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub max_grad_norm: Option<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
    t: u64,
}

impl Adam {
    /// Betas 0.9 / 0.999, eps 1e-8, no clipping.
    pub fn new(n_params: usize, lr: f32) -> Self {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            max_grad_norm: None,
            m: vec![0.0; n_params],
            v: vec![0.0; n_params],
            t: 0,
        }
    }
    pub fn with_eps(mut self, eps: f32) -> Self {
        self.eps = eps;
        self
    }
    pub fn with_max_grad_norm(mut self, max_norm: Option<f32>) -> Self {
        self.max_grad_norm = max_norm;
        self
    }
    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.t
    }
    /// Number of parameters it optimises.
    pub fn len(&self) -> usize {
        self.m.len()
    }
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// One update of `params` from `grads` (clipped in place if a max norm is set). Returns the gradient norm
    /// before clipping.
    pub fn step(&mut self, params: &mut [f32], grads: &mut [f32]) -> f32 {
        assert_eq!(params.len(), self.m.len(), "Adam: parameter count");
        assert_eq!(grads.len(), self.m.len(), "Adam: gradient count");
        let norm = grads.iter().map(|&g| (g as f64) * (g as f64)).sum::<f64>().sqrt() as f32;
        if let Some(max) = self.max_grad_norm {
            if norm > max {
                let scale = max / (norm + 1e-6);
                grads.iter_mut().for_each(|g| *g *= scale);
            }
        }
        self.t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let bc1 = 1.0 - (b1 as f64).powi(self.t.min(i32::MAX as u64) as i32);
        let bc2 = 1.0 - (b2 as f64).powi(self.t.min(i32::MAX as u64) as i32);
        let step_size = (self.lr as f64 / bc1) as f32;
        let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
        for (((p, &g), m), v) in params.iter_mut().zip(grads.iter()).zip(&mut self.m).zip(&mut self.v) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= step_size * *m / (v.sqrt() * inv_sqrt_bc2 + self.eps);
        }
        norm
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn fast_tanh_error_bound() {
        let mut max_err = 0.0f64;
        let mut x = -12.0f32;
        while x <= 12.0 {
            max_err = max_err.max((fast_tanh(x) as f64 - (x as f64).tanh()).abs());
            x += 1e-4;
        }
        // Also tiny magnitudes and extremes.
        for &x in &[0.0f32, 1e-30, -1e-8, 1e-4, 1e4, -1e30, f32::MAX, f32::MIN] {
            max_err = max_err.max((fast_tanh(x) as f64 - (x as f64).tanh()).abs());
        }
        assert!(max_err < FAST_TANH_MAX_ABS_ERROR as f64, "max abs error {max_err}");
        assert!(fast_tanh(9.0) == 1.0 && fast_tanh(-9.0) == -1.0);
        eprintln!("fast_tanh max abs error {max_err:e}");
    }

    #[test]
    fn orthogonal_init_is_orthogonal() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for &(r, c) in &[(5usize, 3usize), (3, 5), (4, 4)] {
            let w = orthogonal(r, c, 1.0, &mut rng);
            // Gram matrix of the smaller dimension is the identity.
            let k = r.min(c);
            for a in 0..k {
                for b in 0..k {
                    let dot: f32 = if r >= c {
                        (0..r).map(|i| w[i * c + a] * w[i * c + b]).sum()
                    } else {
                        (0..c).map(|j| w[a * c + j] * w[b * c + j]).sum()
                    };
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-5, "({r},{c}) gram[{a}][{b}] = {dot}");
                }
            }
        }
    }

    /// `L = 0.5 * sum (y - t)^2`, with its gradient w.r.t. the output.
    fn sq_loss(y: &[f32], t: &[f32]) -> (f64, Vec<f32>) {
        let l = y.iter().zip(t).map(|(&a, &b)| 0.5 * ((a - b) as f64).powi(2)).sum();
        (l, y.iter().zip(t).map(|(&a, &b)| a - b).collect())
    }

    /// Central differences (h = 1e-3, in f32 with the loss summed in f64) against the analytic gradients of a
    /// squared loss through a 3 -> 5 -> 4 -> 2 network (two hidden layers), for parameters and inputs.
    /// Tolerance: |fd - analytic| <= 2e-3 + 1e-2 |analytic|.
    fn grad_check(act: Activation, seed: u64) {
        let sizes = [3, 5, 4, 2];
        let batch = 4;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut net = Mlp::with_init(&sizes, act, seed, Init { hidden_gain: 1.0, output_gain: 1.0 });
        // Non-zero biases so that every parameter matters.
        for p in net.params_mut() {
            *p += rng.random_range(-0.3..0.3);
        }
        let x: Vec<f32> = (0..batch * 3).map(|_| rng.random_range(-1.5..1.5)).collect();
        let t: Vec<f32> = (0..batch * 2).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut tape = Tape::default();
        let y = net.forward(&x, batch, &mut tape).to_vec();
        let (_, gy) = sq_loss(&y, &t);
        let (gp, gx) = net.backward(&mut tape, &gy);
        let h = 1e-3f32;
        let tol = |fd: f64, an: f32| (fd - an as f64).abs() <= 2e-3 + 1e-2 * (an as f64).abs();
        for (i, &g) in gp.iter().enumerate() {
            let orig = net.params()[i];
            net.params_mut()[i] = orig + h;
            let lp = sq_loss(&net.predict(&x, batch), &t).0;
            net.params_mut()[i] = orig - h;
            let lm = sq_loss(&net.predict(&x, batch), &t).0;
            net.params_mut()[i] = orig;
            let fd = (lp - lm) / (2.0 * h as f64);
            assert!(tol(fd, g), "{act:?} param {i}: fd {fd} vs analytic {g}");
        }
        for i in 0..x.len() {
            let mut xp = x.clone();
            xp[i] += h;
            let lp = sq_loss(&net.predict(&xp, batch), &t).0;
            xp[i] -= 2.0 * h;
            let lm = sq_loss(&net.predict(&xp, batch), &t).0;
            let fd = (lp - lm) / (2.0 * h as f64);
            assert!(tol(fd, gx[i]), "{act:?} input {i}: fd {fd} vs analytic {}", gx[i]);
        }
    }

    #[test]
    fn gradient_check_tanh() {
        grad_check(Activation::Tanh, 3);
    }
    #[test]
    fn gradient_check_relu() {
        grad_check(Activation::Relu, 4);
    }
    #[test]
    fn gradient_check_identity() {
        grad_check(Activation::Identity, 5);
    }

    #[test]
    fn forward_matches_naive() {
        let net = Mlp::new(&[3, 4, 2], Activation::Tanh, 9);
        let x = [0.5f32, -1.0, 2.0, 0.1, 0.2, 0.3];
        let y = net.predict(&x, 2);
        for b in 0..2 {
            let mut hdn = [0.0f32; 4];
            for (j, hj) in hdn.iter_mut().enumerate() {
                let z: f32 = net.bias(0)[j] + (0..3).map(|i| x[b * 3 + i] * net.weight(0)[i * 4 + j]).sum::<f32>();
                *hj = z.tanh();
            }
            for k in 0..2 {
                let z: f32 = net.bias(1)[k] + (0..4).map(|j| hdn[j] * net.weight(1)[j * 2 + k]).sum::<f32>();
                assert!((z - y[b * 2 + k]).abs() < 1e-5);
            }
        }
        let mut tape = Tape::default();
        assert_eq!(net.forward(&x, 2, &mut tape), y.as_slice());
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        // f(p) = sum_i c_i (p_i - t_i)^2 with very different curvatures.
        let c = [1.0f32, 10.0, 0.1, 100.0];
        let t = [1.0f32, -2.0, 3.0, 0.5];
        let mut p = vec![0.0f32; 4];
        let f = |p: &[f32]| p.iter().zip(&c).zip(&t).map(|((p, c), t)| c * (p - t).powi(2)).sum::<f32>();
        let f0 = f(&p);
        let mut adam = Adam::new(4, 0.05).with_max_grad_norm(Some(10.0));
        for _ in 0..2000 {
            let mut g: Vec<f32> = p.iter().zip(&c).zip(&t).map(|((p, c), t)| 2.0 * c * (p - t)).collect();
            adam.step(&mut p, &mut g);
        }
        assert!(f(&p) < 1e-4 * f0, "f went from {f0} to {}", f(&p));
        assert_eq!(adam.steps(), 2000);
    }

    #[test]
    fn adam_clips_the_gradient_norm() {
        let mut adam = Adam::new(2, 0.1).with_max_grad_norm(Some(1.0));
        let mut p = vec![0.0f32; 2];
        let mut g = vec![30.0f32, 40.0];
        let norm = adam.step(&mut p, &mut g);
        assert!((norm - 50.0).abs() < 1e-4);
        assert!((g[0] - 0.6).abs() < 1e-4 && (g[1] - 0.8).abs() < 1e-4);
        // The first Adam step moves each coordinate by lr (sign of the gradient).
        assert!((p[0] + 0.1).abs() < 1e-4 && (p[1] + 0.1).abs() < 1e-4);
    }

    #[test]
    fn save_load_round_trip_and_shape_errors() {
        let dir = std::env::temp_dir().join(format!("edirl-learn-nn-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("net.json");
        let net = Mlp::new(&[11, 64, 64, 1], Activation::Tanh, 7);
        net.save_json(&path).unwrap();
        let back = Mlp::load_json(&path).unwrap();
        assert_eq!(back, net);
        let mut other = Mlp::new(&[11, 64, 64, 1], Activation::Tanh, 8);
        other.load_params_json(&path).unwrap();
        assert_eq!(other, net);

        let mut wrong = Mlp::new(&[11, 32, 1], Activation::Tanh, 7);
        let err = wrong.load_params_json(&path).unwrap_err();
        assert!(matches!(err, NnError::ShapeMismatch { .. }), "{err}");
        assert!(err.to_string().contains("[11, 32, 1]"), "{err}");

        let bad = r#"{"sizes":[2,1],"activation":"Tanh","params":[1.0,2.0]}"#;
        let err = serde_json::from_str::<Mlp>(bad).unwrap_err();
        assert!(err.to_string().contains("need 3 parameters, found 2"), "{err}");
        assert!(wrong.set_params(&[0.0; 3]).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Forward + backward + Adam steps per second for 11 -> 64 -> 64 -> 1 tanh (platform notes: ~13,400 at batch
    /// 64 and ~540 at batch 2048). Run with `cargo test --release -p edirl-learn -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn bench_mlp_steps_per_second() {
        let net_sizes = [11, 64, 64, 1];
        for &(batch, seconds) in &[(64usize, 2.0f64), (2048, 3.0)] {
            let mut net = Mlp::new(&net_sizes, Activation::Tanh, 1);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
            let x: Vec<f32> = (0..batch * 11).map(|_| rng.random_range(-1.0..1.0)).collect();
            let t: Vec<f32> = (0..batch).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut adam = Adam::new(net.num_params(), 1e-4).with_max_grad_norm(Some(0.5));
            let mut tape = Tape::default();
            let mut grads = vec![0.0; net.num_params()];
            let mut gy = vec![0.0; batch];
            let start = std::time::Instant::now();
            let mut steps = 0u64;
            while start.elapsed().as_secs_f64() < seconds {
                let y = net.forward(&x, batch, &mut tape);
                gy.iter_mut().zip(y).zip(&t).for_each(|((g, &y), &t)| *g = (y - t) / batch as f32);
                net.backward_into(&mut tape, &gy, &mut grads, None);
                adam.step(net.params_mut(), &mut grads);
                steps += 1;
            }
            let rate = steps as f64 / start.elapsed().as_secs_f64();
            eprintln!("MLP 11-64-64-1 tanh, batch {batch}: {rate:.0} forward+backward+Adam steps/s");
        }
    }
}
