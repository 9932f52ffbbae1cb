//! The expression decoupling module (EDM): image → `(e, p, m)`, a ResNet backbone and one fully
//! connected head, trained self-supervised with the paper's landmark loss through the head model.
//!
//! ## Network
//! ResNet-18/34 (basic blocks) or ResNet-50 (bottlenecks) with a configurable base width (64 is
//! the paper's; 16 trains in minutes on a CPU), global average pooling, then one linear layer to
//! `[e (E) | p (4: global rotation axis-angle, jaw) | m (S) | camera (3: log scale, t_u, t_v)]`.
//!
//! ## Loss
//! `L_ldk`: the 68 landmarks of the head model for the predicted `(e, p, m)`
//! ([`DiffLandmarks`], differentiable: linear blend shapes, jaw skinning, Rodrigues rotation,
//! orthographic projection along the face's view axis) are aligned to the detected ones by the
//! best scale and translation (closed form, per image), then the L1 distance over the visible
//! landmarks, in units of the image size. Priors that keep it identifiable: `λ_e‖e‖² + λ_m‖m‖²
//! + λ_p·jaw²` (means over components; the head model's units are one standard deviation of
//! shape and one full action unit). The camera outputs are trained to the best-fit camera
//! (detached) so `infer` can draw the reconstruction without target landmarks.
//!
//! The pupils (landmarks 68, 69) are not used: the embedded model puts them on the eye joints,
//! which the EDM does not predict.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{AdaptiveAvgPool2d, AdaptiveAvgPool2dConfig, MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, PaddingConfig2d, Relu};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::head::{HeadModel, LandmarkEmbedding};
use crate::tensors::with_device_rng;

/// Architecture and loss settings (saved as `config.json` beside the weights).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EdmConfig {
    /// 18, 34 or 50.
    pub depth: usize,
    /// Channels of the first stage (64 in the paper).
    pub width: usize,
    /// Square input size (pixels).
    pub image_size: usize,
    pub expr_dims: usize,
    pub shape_dims: usize,
    pub lambda_expression: f64,
    pub lambda_shape: f64,
    pub lambda_jaw: f64,
}

impl EdmConfig {
    pub fn output_dims(&self) -> usize {
        self.expr_dims + 4 + self.shape_dims + 3
    }
}

#[derive(Module, Debug)]
pub struct BasicBlock {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    down: Option<Conv2d>,
    down_bn: Option<BatchNorm>,
    relu: Relu,
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(k / 2, k / 2, k / 2, k / 2))
        .with_bias(false)
        .init(device)
}

impl BasicBlock {
    fn new(cin: usize, cout: usize, stride: usize, device: &Device) -> Self {
        let needs_down = stride != 1 || cin != cout;
        Self {
            conv1: conv(cin, cout, 3, stride, device),
            bn1: BatchNormConfig::new(cout).init(device),
            conv2: conv(cout, cout, 3, 1, device),
            bn2: BatchNormConfig::new(cout).init(device),
            down: needs_down.then(|| conv(cin, cout, 1, stride, device)),
            down_bn: needs_down.then(|| BatchNormConfig::new(cout).init(device)),
            relu: Relu::new(),
        }
    }
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self
            .relu
            .forward(self.bn1.forward(self.conv1.forward(x.clone())));
        let y = self.bn2.forward(self.conv2.forward(y));
        let skip = match (&self.down, &self.down_bn) {
            (Some(d), Some(b)) => b.forward(d.forward(x)),
            _ => x,
        };
        self.relu.forward(y + skip)
    }
}

#[derive(Module, Debug)]
pub struct Bottleneck {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    conv3: Conv2d,
    bn3: BatchNorm,
    down: Option<Conv2d>,
    down_bn: Option<BatchNorm>,
    relu: Relu,
}

impl Bottleneck {
    fn new(cin: usize, mid: usize, stride: usize, device: &Device) -> Self {
        let cout = mid * 4;
        let needs_down = stride != 1 || cin != cout;
        Self {
            conv1: conv(cin, mid, 1, 1, device),
            bn1: BatchNormConfig::new(mid).init(device),
            conv2: conv(mid, mid, 3, stride, device),
            bn2: BatchNormConfig::new(mid).init(device),
            conv3: conv(mid, cout, 1, 1, device),
            bn3: BatchNormConfig::new(cout).init(device),
            down: needs_down.then(|| conv(cin, cout, 1, stride, device)),
            down_bn: needs_down.then(|| BatchNormConfig::new(cout).init(device)),
            relu: Relu::new(),
        }
    }
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self
            .relu
            .forward(self.bn1.forward(self.conv1.forward(x.clone())));
        let y = self.relu.forward(self.bn2.forward(self.conv2.forward(y)));
        let y = self.bn3.forward(self.conv3.forward(y));
        let skip = match (&self.down, &self.down_bn) {
            (Some(d), Some(b)) => b.forward(d.forward(x)),
            _ => x,
        };
        self.relu.forward(y + skip)
    }
}

/// The EDM network.
#[derive(Module, Debug)]
pub struct Edm {
    stem: Conv2d,
    stem_bn: BatchNorm,
    stem_pool: MaxPool2d,
    basic: Vec<BasicBlock>,
    bottleneck: Vec<Bottleneck>,
    pool: AdaptiveAvgPool2d,
    head: Linear,
    relu: Relu,
}

/// What the EDM predicts for a batch.
pub struct EdmOutput {
    /// `[B, E]`, `[B, 4]` (axis-angle, jaw), `[B, S]`, `[B, 3]` (log scale, t_u, t_v in image units).
    pub expression: Tensor<2>,
    pub pose: Tensor<2>,
    pub shape: Tensor<2>,
    pub camera: Tensor<2>,
}

impl Edm {
    /// A network of `cfg`'s shape with burn's default initialisation, drawn from the device's
    /// generator wherever it stands (under its lock, so a seeded draw elsewhere is not disturbed).
    pub fn new(cfg: &EdmConfig, device: &Device) -> Self {
        with_device_rng(device, None, || Self::init_lazily(cfg, device))
    }

    /// A network whose initial weights depend only on `seed` (seeded and drawn under one lock).
    pub fn seeded(cfg: &EdmConfig, seed: u64, device: &Device) -> Self {
        with_device_rng(device, Some(seed), || Self::init_lazily(cfg, device))
    }

    /// The network with its parameters still undrawn (burn draws each at its first use).
    pub(crate) fn init_lazily(cfg: &EdmConfig, device: &Device) -> Self {
        let (blocks, bottleneck) = match cfg.depth {
            34 => ([3, 4, 6, 3], false),
            50 => ([3, 4, 6, 3], true),
            _ => ([2, 2, 2, 2], false),
        };
        let w = cfg.width;
        let mut basic = Vec::new();
        let mut bottle = Vec::new();
        let mut cin = w;
        for (stage, &n) in blocks.iter().enumerate() {
            let ch = w << stage;
            for b in 0..n {
                let stride = if b == 0 && stage > 0 { 2 } else { 1 };
                if bottleneck {
                    bottle.push(Bottleneck::new(cin, ch, stride, device));
                    cin = ch * 4;
                } else {
                    basic.push(BasicBlock::new(cin, ch, stride, device));
                    cin = ch;
                }
            }
        }
        Self {
            stem: conv(3, w, 7, 2, device),
            stem_bn: BatchNormConfig::new(w).init(device),
            stem_pool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            basic,
            bottleneck: bottle,
            pool: AdaptiveAvgPool2dConfig::new([1, 1]).init(),
            head: LinearConfig::new(cin, cfg.output_dims()).init(device),
            relu: Relu::new(),
        }
    }

    /// `images`: `[B, 3, H, W]`, values in `[0, 1]`.
    pub fn forward(&self, images: Tensor<4>, cfg: &EdmConfig) -> EdmOutput {
        let x = (images - 0.5) * 4.0;
        let mut x = self.stem_pool.forward(
            self.relu
                .forward(self.stem_bn.forward(self.stem.forward(x))),
        );
        for b in &self.basic {
            x = b.forward(x);
        }
        for b in &self.bottleneck {
            x = b.forward(x);
        }
        let [n, c, _, _] = x.dims();
        let f: Tensor<2> = self.pool.forward(x).reshape([n, c]);
        let out = self.head.forward(f);
        let (e, s) = (cfg.expr_dims, cfg.shape_dims);
        EdmOutput {
            expression: out.clone().narrow(1, 0, e),
            pose: out.clone().narrow(1, e, 4) * 0.3,
            shape: out.clone().narrow(1, e + 4, s),
            camera: out.narrow(1, e + 4 + s, 3),
        }
    }
}

/// The head model's 68 landmarks as a differentiable function of `(e, p, m)` on tensors.
pub struct DiffLandmarks {
    base: Tensor<2>,
    shape_rows: Tensor<2>,
    expr_rows: Tensor<2>,
    jaw_w: Tensor<2>,
    hinge: [f64; 2],
}

/// Landmarks used by the EDM (the 68 iBUG points).
pub const EDM_LANDMARKS: usize = 68;

impl DiffLandmarks {
    pub fn new(model: &HeadModel, device: &Device) -> Self {
        let (s, e) = (model.shape_count(), model.expr_count());
        let mut base = Vec::with_capacity(EDM_LANDMARKS * 3);
        let mut srows = vec![0.0f32; EDM_LANDMARKS * 3 * s];
        let mut erows = vec![0.0f32; EDM_LANDMARKS * 3 * e];
        let mut jaw = Vec::with_capacity(EDM_LANDMARKS);
        for l in 0..EDM_LANDMARKS {
            let corners: Vec<(usize, f64)> = match model.landmarks.get(l) {
                Some(LandmarkEmbedding::Mesh { face, weights }) => {
                    let f = model.faces[*face];
                    (0..3).map(|c| (f[c] as usize, weights[c])).collect()
                }
                _ => Vec::new(),
            };
            let mut p = [0.0f64; 3];
            let mut w = 0.0;
            for &(v, b) in &corners {
                for d in 0..3 {
                    p[d] += b * model.template_m[v][d];
                    for j in 0..s {
                        srows[(l * 3 + d) * s + j] += (b * model.shape_dirs[(3 * v + d, j)]) as f32;
                    }
                    for j in 0..e {
                        erows[(l * 3 + d) * e + j] += (b * model.expr_dirs[(3 * v + d, j)]) as f32;
                    }
                }
                w += b * model.weights[(v, crate::head::JOINT_JAW)];
            }
            base.extend(p.iter().map(|x| *x as f32));
            jaw.push(w as f32);
        }
        // The jaw's rest position, as the fit takes it (`Fitter::new`): fixed joints, or FLAME's
        // regressor on the zero-shape mesh.
        let jaw_rest =
            model.joint_rest(&model.shaped(&model.zero_params()))[crate::head::JOINT_JAW];
        let hinge = [jaw_rest.x, jaw_rest.z];
        Self {
            base: Tensor::from_data(TensorData::new(base, [1, EDM_LANDMARKS * 3]), device),
            shape_rows: Tensor::from_data(TensorData::new(srows, [EDM_LANDMARKS * 3, s]), device),
            expr_rows: Tensor::from_data(TensorData::new(erows, [EDM_LANDMARKS * 3, e]), device),
            jaw_w: Tensor::from_data(TensorData::new(jaw, [1, EDM_LANDMARKS]), device),
            hinge,
        }
    }

    /// Projected landmarks `[B, 68, 2]` (metres, orthographic: `u = y`, `v = -z`).
    pub fn project(&self, expression: Tensor<2>, pose: Tensor<2>, shape: Tensor<2>) -> Tensor<3> {
        let [b, _] = expression.dims();
        let x3 = self.base.clone()
            + shape.matmul(self.shape_rows.clone().transpose())
            + expression.matmul(self.expr_rows.clone().transpose());
        let x3: Tensor<3> = x3.reshape([b, EDM_LANDMARKS, 3]);
        let comp = |t: &Tensor<3>, k: usize| -> Tensor<2> {
            t.clone().narrow(2, k, 1).reshape([b, EDM_LANDMARKS])
        };
        let (x, y, z) = (comp(&x3, 0), comp(&x3, 1), comp(&x3, 2));
        // Jaw: rotation about +y through the hinge, blended by the skinning weight.
        let th = pose.clone().narrow(1, 3, 1);
        let (c, s) = (th.clone().cos(), th.sin());
        let (hx, hz) = (self.hinge[0], self.hinge[1]);
        let dx = x.clone() - hx;
        let dz = z.clone() - hz;
        let xr = c.clone() * dx.clone() + s.clone() * dz.clone() + hx;
        let zr = c * dz - s * dx + hz;
        let x = x.clone() + self.jaw_w.clone() * (xr - x);
        let z = z.clone() + self.jaw_w.clone() * (zr - z);
        // Global rotation (Rodrigues).
        let aa = pose.narrow(1, 0, 3);
        let th = (aa.clone().powi_scalar(2).sum_dim(1) + 1e-10).sqrt();
        let k = aa / th.clone();
        let (kx, ky, kz) = (
            k.clone().narrow(1, 0, 1),
            k.clone().narrow(1, 1, 1),
            k.narrow(1, 2, 1),
        );
        let (st, ct) = (th.clone().sin(), th.cos());
        let vt = ct.clone().neg() + 1.0;
        // R = I + sinθ K + (1 − cosθ) K², rows 1 and 2 (y and z) are all the projection needs.
        let r10 = st.clone() * kz.clone() + vt.clone() * kx.clone() * ky.clone();
        let r11 = ct.clone() + vt.clone() * ky.clone() * ky.clone();
        let r12 = st.clone().neg() * kx.clone() + vt.clone() * ky.clone() * kz.clone();
        let r20 = st.clone().neg() * ky.clone() + vt.clone() * kx.clone() * kz.clone();
        let r21 = st * kx + vt.clone() * ky * kz.clone();
        let r22 = ct + vt * kz.clone() * kz;
        let yg = r10 * x.clone() + r11 * y.clone() + r12 * z.clone();
        let zg = r20 * x + r21 * y + r22 * z;
        Tensor::stack(vec![yg, zg.neg()], 2)
    }
}

/// The landmark loss of a batch and its `L_ldk` part: `(total, L_ldk)`.
/// `target`: `[B, 68, 2]` in image units (pixels / image size); `visible`: `[B, 68]` (0/1).
pub fn landmark_loss(
    out: &EdmOutput,
    lm: &DiffLandmarks,
    target: Tensor<3>,
    visible: Tensor<2>,
    cfg: &EdmConfig,
) -> (Tensor<1>, Tensor<1>) {
    let p = lm.project(out.expression.clone(), out.pose.clone(), out.shape.clone());
    let [b, n, _] = p.dims();
    let w: Tensor<3> = visible.reshape([b, n, 1]);
    let wsum = w.clone().sum_dim(1) + 1e-6; // [B,1,1]
    let pbar = (p.clone() * w.clone()).sum_dim(1) / wsum.clone();
    let tbar = (target.clone() * w.clone()).sum_dim(1) / wsum.clone();
    let pc = p - pbar;
    let tc = target.clone() - tbar.clone();
    let num = (pc.clone() * tc * w.clone()).sum_dim(1).sum_dim(2);
    let den = (pc.clone().powi_scalar(2) * w.clone())
        .sum_dim(1)
        .sum_dim(2)
        + 1e-9;
    let scale = num / den; // [B,1,1]
    let aligned = pc * scale.clone() + tbar.clone();
    let l1 = ((aligned - target).abs() * w).sum_dim(1).sum_dim(2) / (wsum.clone() * 2.0);
    let ldk: Tensor<1> = l1.mean().reshape([1]);
    // Camera head learns the best-fit camera (detached): log scale and the translation of the
    // model origin.
    let cam_target = Tensor::cat(
        vec![
            scale.clone().clamp_min(1e-6).log().reshape([b, 1]),
            tbar.reshape([b, 2]),
        ],
        1,
    )
    .detach();
    let cam = (out.camera.clone() - cam_target).abs().mean().reshape([1]);
    let prior = out.expression.clone().powi_scalar(2).mean().reshape([1]) * cfg.lambda_expression
        + out.shape.clone().powi_scalar(2).mean().reshape([1]) * cfg.lambda_shape
        + out
            .pose
            .clone()
            .narrow(1, 3, 1)
            .powi_scalar(2)
            .mean()
            .reshape([1])
            * cfg.lambda_jaw;
    (ldk.clone() + prior + cam * 0.1, ldk)
}
