//! The dynamics ensemble of PDDM (docs/reference.md §8): K MLPs (ReLU hidden layers) mapping the
//! normalised (x, u) to the normalised state change Δx = x' − x, trained by Adam on the MSE
//! with candle; every member starts from its own seeded initialisation and sees its own
//! seeded minibatch order.
//!
//! Weights live here as plain `f32` vectors (row-major `in × out`), so the run state
//! serialises exactly and the planner can evaluate them either with candle or with the
//! plain-Rust forward pass [`Mlp::forward_rust`] (see the module doc of `pddm`).

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::LearnError;

fn nn_err(e: candle_core::Error) -> LearnError {
    LearnError::Config(format!("candle: {e}"))
}

/// Per-component mean and standard deviation (floored at 1e-6) of a set of vectors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl Stats {
    pub fn identity(n: usize) -> Self {
        Self {
            mean: vec![0.0; n],
            std: vec![1.0; n],
        }
    }

    /// Statistics of `rows` (each of length `n`).
    pub fn of<'a>(n: usize, rows: impl Iterator<Item = &'a [f64]>) -> Self {
        let (mut k, mut s, mut sq) = (0.0, vec![0.0; n], vec![0.0; n]);
        for r in rows {
            k += 1.0;
            for i in 0..n {
                s[i] += r[i];
                sq[i] += r[i] * r[i];
            }
        }
        if k == 0.0 {
            return Self::identity(n);
        }
        let mean: Vec<f64> = s.iter().map(|v| v / k).collect();
        let std = (0..n)
            .map(|i| (sq[i] / k - mean[i] * mean[i]).max(0.0).sqrt().max(1e-6))
            .collect();
        Self { mean, std }
    }

    /// (v − mean)/std, component by component, as network input.
    pub fn standardise<'a>(&'a self, v: &'a [f64]) -> impl Iterator<Item = f32> + 'a {
        v.iter()
            .zip(self.mean.iter().zip(&self.std))
            .map(|(v, (m, sd))| ((v - m) / sd) as f32)
    }
}

/// The normalisation of inputs and outputs, recomputed from all data at every fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    pub x: Stats,
    pub u: Stats,
    pub dx: Stats,
}

/// One MLP: `weights[l]` is `sizes[l] × sizes[l+1]` row-major, `biases[l]` has `sizes[l+1]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    pub sizes: Vec<usize>,
    pub weights: Vec<Vec<f32>>,
    pub biases: Vec<Vec<f32>>,
}

impl Mlp {
    /// PyTorch's default initialisation, U(±1/√fan_in) for weights and biases, from `rng`.
    pub fn random(sizes: &[usize], rng: &mut impl Rng) -> Self {
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for l in 0..sizes.len() - 1 {
            let bound = 1.0 / (sizes[l] as f32).sqrt();
            weights.push(
                (0..sizes[l] * sizes[l + 1])
                    .map(|_| rng.random_range(-bound..bound))
                    .collect(),
            );
            biases.push(
                (0..sizes[l + 1])
                    .map(|_| rng.random_range(-bound..bound))
                    .collect(),
            );
        }
        Self {
            sizes: sizes.to_vec(),
            weights,
            biases,
        }
    }

    fn n_in(&self) -> usize {
        self.sizes[0]
    }

    fn n_out(&self) -> usize {
        *self.sizes.last().expect("an MLP has layers")
    }

    /// The forward pass on `n` rows of `input` (row-major `n × sizes[0]`), plain Rust.
    pub fn forward_rust(&self, input: &[f32], n: usize) -> Vec<f32> {
        let mut h = input.to_vec();
        let layers = self.weights.len();
        for l in 0..layers {
            let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
            let w = &self.weights[l];
            let mut out = Vec::with_capacity(n * fo);
            for _ in 0..n {
                out.extend_from_slice(&self.biases[l]);
            }
            for r in 0..n {
                let row = &h[r * fi..(r + 1) * fi];
                let o = &mut out[r * fo..(r + 1) * fo];
                for (i, &xi) in row.iter().enumerate() {
                    let wi = &w[i * fo..(i + 1) * fo];
                    for (oj, &wij) in o.iter_mut().zip(wi) {
                        *oj += xi * wij;
                    }
                }
            }
            if l + 1 < layers {
                for v in &mut out {
                    *v = v.max(0.0);
                }
            }
            h = out;
        }
        h
    }

    /// The forward pass on `n` rows through candle's own matrix kernel (`gemm`, one thread),
    /// without candle's tensors: the products, bias additions and ReLUs of candle's `matmul`,
    /// `broadcast_add` and `relu` on one thread, hence the same bits (a test checks against
    /// candle), without a tensor per call and without candle's thread pools, whose spinning
    /// workers compete with the evaluation's own parallel episodes (docs/benchmarks.md).
    pub fn forward_gemm(&self, input: &[f32], n: usize) -> Vec<f32> {
        let mut h = input[..n * self.n_in()].to_vec();
        let layers = self.weights.len();
        for l in 0..layers {
            let (k, fo) = (self.sizes[l], self.sizes[l + 1]);
            assert!(
                self.weights[l].len() == k * fo && self.biases[l].len() == fo,
                "layer {l}: weights and biases do not match sizes {k} × {fo}"
            );
            let mut out = vec![0f32; n * fo];
            if n > 0 {
                // SAFETY: `out` is n × fo, `h` n × k and the weights k × fo (asserted above),
                // all row-major and contiguous; `out` is written, not read (read_dst = false),
                // as candle calls it.
                unsafe {
                    gemm::gemm(
                        n,
                        fo,
                        k,
                        out.as_mut_ptr(),
                        1,
                        fo as isize,
                        false,
                        h.as_ptr(),
                        1,
                        k as isize,
                        self.weights[l].as_ptr(),
                        1,
                        fo as isize,
                        0.0,
                        1.0,
                        false,
                        false,
                        false,
                        gemm::Parallelism::None,
                    )
                }
            }
            for row in out.chunks_exact_mut(fo) {
                for (o, b) in row.iter_mut().zip(&self.biases[l]) {
                    *o += *b;
                }
            }
            if l + 1 < layers {
                for v in &mut out {
                    *v = v.max(0.0);
                }
            }
            h = out;
        }
        h
    }

    /// The layers as candle variables (for training) .
    fn to_vars(&self, dev: &Device) -> Result<Vec<(Var, Var)>, LearnError> {
        (0..self.weights.len())
            .map(|l| {
                let w = Var::from_vec(
                    self.weights[l].clone(),
                    (self.sizes[l], self.sizes[l + 1]),
                    dev,
                )
                .map_err(nn_err)?;
                let b = Var::from_vec(self.biases[l].clone(), (1, self.sizes[l + 1]), dev)
                    .map_err(nn_err)?;
                Ok((w, b))
            })
            .collect()
    }

    fn set_from_vars(&mut self, vars: &[(Var, Var)]) -> Result<(), LearnError> {
        for (l, (w, b)) in vars.iter().enumerate() {
            self.weights[l] = w.flatten_all().and_then(|t| t.to_vec1()).map_err(nn_err)?;
            self.biases[l] = b.flatten_all().and_then(|t| t.to_vec1()).map_err(nn_err)?;
        }
        Ok(())
    }
}

/// One member's raw (normalised) output by candle's tensors: the reference of
/// [`Mlp::forward_gemm`].
#[cfg(test)]
fn forward_member_candle(m: &Mlp, inp: Vec<f32>, n: usize) -> candle_core::Result<Vec<f32>> {
    let dev = Device::Cpu;
    let input = Tensor::from_vec(inp, (n, m.n_in()), &dev)?;
    let layers = (0..m.weights.len())
        .map(|l| {
            Ok((
                Tensor::from_slice(&m.weights[l], (m.sizes[l], m.sizes[l + 1]), &dev)?,
                Tensor::from_slice(&m.biases[l], (1, m.sizes[l + 1]), &dev)?,
            ))
        })
        .collect::<candle_core::Result<Vec<_>>>()?;
    forward_candle(&layers, &input)?
        .flatten_all()?
        .to_vec1::<f32>()
}

/// The candle forward pass of one MLP given as (weight, bias) tensors.
fn forward_candle(layers: &[(Tensor, Tensor)], input: &Tensor) -> candle_core::Result<Tensor> {
    let mut h = input.clone();
    for (l, (w, b)) in layers.iter().enumerate() {
        h = h.matmul(w)?.broadcast_add(b)?;
        if l + 1 < layers.len() {
            h = h.relu()?;
        }
    }
    Ok(h)
}

/// Training settings of one fit (docs/reference.md §8: Adam lr 1e-3, batch 512, 40 epochs).
#[derive(Clone, Copy, Debug)]
pub struct FitSettings {
    pub lr: f64,
    pub batch: usize,
    pub epochs: usize,
}

/// One transition (x, u, x').
#[derive(Clone, Debug)]
pub struct Sample<'a> {
    pub x: &'a [f64],
    pub u: &'a [f64],
    pub x_next: &'a [f64],
}

/// K dynamics models and their normalisation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ensemble {
    pub nx: usize,
    pub nu: usize,
    pub members: Vec<Mlp>,
    pub norm: Normaliser,
}

impl Ensemble {
    /// `k` MLPs nx+nu → hidden… → nx, member i initialised from `ChaCha8(seed, i)`.
    pub fn new(nx: usize, nu: usize, hidden: &[usize], k: usize, seed: u64) -> Self {
        let mut sizes = vec![nx + nu];
        sizes.extend_from_slice(hidden);
        sizes.push(nx);
        let members = (0..k)
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(i as u64);
                Mlp::random(&sizes, &mut rng)
            })
            .collect();
        Self {
            nx,
            nu,
            members,
            norm: Normaliser {
                x: Stats::identity(nx),
                u: Stats::identity(nu),
                dx: Stats::identity(nx),
            },
        }
    }

    /// Checks a restored ensemble's shapes.
    pub fn validate(&self) -> Result<(), String> {
        if self.members.is_empty() {
            return Err("the ensemble has no members".into());
        }
        for (i, m) in self.members.iter().enumerate() {
            if m.n_in() != self.nx + self.nu || m.n_out() != self.nx {
                return Err(format!(
                    "member {i} maps {} → {}, expected {} → {}",
                    m.n_in(),
                    m.n_out(),
                    self.nx + self.nu,
                    self.nx
                ));
            }
            for l in 0..m.weights.len() {
                if m.weights[l].len() != m.sizes[l] * m.sizes[l + 1]
                    || m.biases[l].len() != m.sizes[l + 1]
                {
                    return Err(format!("member {i}, layer {l}: wrong number of weights"));
                }
            }
        }
        let n = &self.norm;
        if n.x.mean.len() != self.nx || n.u.mean.len() != self.nu || n.dx.mean.len() != self.nx {
            return Err("normaliser dimensions differ from the ensemble's".into());
        }
        for (name, st) in [("x", &n.x), ("u", &n.u), ("dx", &n.dx)] {
            if st.std.len() != st.mean.len()
                || st.std.iter().any(|v| !(v.is_finite() && *v > 0.0))
                || st.mean.iter().any(|v| !v.is_finite())
            {
                return Err(format!(
                    "normaliser {name}: mean and std need equal lengths, finite, std > 0"
                ));
            }
        }
        Ok(())
    }

    /// The normalised network input [(x − μx)/σx, (u − μu)/σu] of one row.
    fn push_input(&self, x: &[f64], u: &[f64], out: &mut Vec<f32>) {
        let n = &self.norm;
        out.extend(n.x.standardise(&x[..self.nx]));
        out.extend(n.u.standardise(&u[..self.nu]));
    }

    /// Fits every member on all `data` (continuing from the current weights, a fresh Adam per
    /// fit, the normalisation recomputed from `data`); returns the mean over members of the
    /// last epoch's mean minibatch MSE (normalised units).
    pub fn fit(
        &mut self,
        data: &[Sample<'_>],
        s: FitSettings,
        seed: u64,
    ) -> Result<f64, LearnError> {
        if data.is_empty() {
            return Err(LearnError::Config("PDDM: no data to fit".into()));
        }
        let (nx, nu) = (self.nx, self.nu);
        for (k, d) in data.iter().enumerate() {
            if d.x.len() != nx || d.u.len() != nu || d.x_next.len() != nx {
                return Err(LearnError::Config(format!(
                    "PDDM: transition {k} has dims ({}, {}, {}), expected ({nx}, {nu}, {nx})",
                    d.x.len(),
                    d.u.len(),
                    d.x_next.len()
                )));
            }
            if d.x
                .iter()
                .chain(d.u)
                .chain(d.x_next)
                .any(|v| !v.is_finite())
            {
                return Err(LearnError::Config(format!(
                    "PDDM: transition {k} is not finite"
                )));
            }
        }
        let dxs: Vec<Vec<f64>> = data
            .iter()
            .map(|d| (0..nx).map(|i| d.x_next[i] - d.x[i]).collect())
            .collect();
        self.norm = Normaliser {
            x: Stats::of(nx, data.iter().map(|d| d.x)),
            u: Stats::of(nu, data.iter().map(|d| d.u)),
            dx: Stats::of(nx, dxs.iter().map(|v| v.as_slice())),
        };
        let n = data.len();
        let dev = Device::Cpu;
        let mut inp = Vec::with_capacity(n * (nx + nu));
        for d in data {
            self.push_input(d.x, d.u, &mut inp);
        }
        let tgt: Vec<f32> = dxs
            .iter()
            .flat_map(|dx| self.norm.dx.standardise(&dx[..nx]))
            .collect();
        let inp = Tensor::from_vec(inp, (n, nx + nu), &dev).map_err(nn_err)?;
        let tgt = Tensor::from_vec(tgt, (n, nx), &dev).map_err(nn_err)?;
        let batch = s.batch.max(1);
        let mut losses = Vec::with_capacity(self.members.len());
        for (m_i, member) in self.members.iter_mut().enumerate() {
            let vars = member.to_vars(&dev)?;
            let mut opt = AdamW::new(
                vars.iter()
                    .flat_map(|(w, b)| [w.clone(), b.clone()])
                    .collect(),
                ParamsAdamW {
                    lr: s.lr,
                    beta1: 0.9,
                    beta2: 0.999,
                    eps: 1e-8,
                    weight_decay: 0.0,
                },
            )
            .map_err(nn_err)?;
            let layers: Vec<(Tensor, Tensor)> = vars
                .iter()
                .map(|(w, b)| (w.as_tensor().clone(), b.as_tensor().clone()))
                .collect();
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(m_i as u64);
            let mut idx: Vec<u32> = (0..n as u32).collect();
            let mut last = 0.0;
            for _ in 0..s.epochs {
                idx.shuffle(&mut rng);
                let (mut sum, mut cnt) = (0.0, 0usize);
                for chunk in idx.chunks(batch) {
                    let ix = Tensor::from_slice(chunk, chunk.len(), &dev).map_err(nn_err)?;
                    let xb = inp.index_select(&ix, 0).map_err(nn_err)?;
                    let yb = tgt.index_select(&ix, 0).map_err(nn_err)?;
                    let pred = forward_candle(&layers, &xb).map_err(nn_err)?;
                    let loss = candle_nn::loss::mse(&pred, &yb).map_err(nn_err)?;
                    opt.backward_step(&loss).map_err(nn_err)?;
                    sum += loss.to_scalar::<f32>().map_err(nn_err)? as f64;
                    cnt += 1;
                }
                last = sum / cnt as f64;
            }
            member.set_from_vars(&vars)?;
            losses.push(last);
        }
        Ok(losses.iter().sum::<f64>() / losses.len() as f64)
    }

    /// The next states predicted by every member for `n` rows, member m starting from its own
    /// states `xs[m]` (`n × nx`, row-major, physical units) under the common actions `u`
    /// (`n × nu`): `out[m]` is member m's `n × nx`. `candle` selects the backend of the matrix
    /// products: candle's kernel ([`Mlp::forward_gemm`]) or the plain loop (same weights;
    /// results agree to f32 rounding).
    pub fn predict_members(
        &self,
        xs: &[&[f64]],
        u: &[f64],
        n: usize,
        candle: bool,
    ) -> Vec<Vec<f64>> {
        let (nx, nu) = (self.nx, self.nu);
        assert_eq!(xs.len(), self.members.len(), "one state batch per member");
        let d = &self.norm.dx;
        self.members
            .iter()
            .zip(xs)
            .map(|(m, x)| {
                let mut inp = Vec::with_capacity(n * (nx + nu));
                for r in 0..n {
                    self.push_input(&x[r * nx..(r + 1) * nx], &u[r * nu..(r + 1) * nu], &mut inp);
                }
                let raw = if candle {
                    m.forward_gemm(&inp, n)
                } else {
                    m.forward_rust(&inp, n)
                };
                let mut xn = x[..n * nx].to_vec();
                for r in 0..n {
                    for i in 0..nx {
                        // x' = x + Δx, Δx un-normalised.
                        xn[r * nx + i] += raw[r * nx + i] as f64 * d.std[i] + d.mean[i];
                    }
                }
                xn
            })
            .collect()
    }

    /// Every member's prediction from the same states `x`.
    pub fn predict(&self, x: &[f64], u: &[f64], n: usize, candle: bool) -> Vec<Vec<f64>> {
        let xs: Vec<&[f64]> = vec![x; self.members.len()];
        self.predict_members(&xs, u, n, candle)
    }

    /// Writes the weights and the normalisation as safetensors (`m{i}.w{l}`, `m{i}.b{l}`,
    /// `norm.{x,u,dx}.{mean,std}`), atomically.
    pub fn save_safetensors(&self, path: &std::path::Path) -> Result<(), LearnError> {
        let dev = Device::Cpu;
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (i, m) in self.members.iter().enumerate() {
            for l in 0..m.weights.len() {
                let w = Tensor::from_slice(&m.weights[l], (m.sizes[l], m.sizes[l + 1]), &dev)
                    .map_err(nn_err)?;
                let b = Tensor::from_slice(&m.biases[l], m.sizes[l + 1], &dev).map_err(nn_err)?;
                map.insert(format!("m{i}.w{l}"), w);
                map.insert(format!("m{i}.b{l}"), b);
            }
        }
        for (name, s) in [
            ("x", &self.norm.x),
            ("u", &self.norm.u),
            ("dx", &self.norm.dx),
        ] {
            for (what, v) in [("mean", &s.mean), ("std", &s.std)] {
                let t = Tensor::from_slice(v, v.len(), &dev)
                    .and_then(|t| t.to_dtype(DType::F64))
                    .map_err(nn_err)?;
                map.insert(format!("norm.{name}.{what}"), t);
            }
        }
        let tmp = path.with_extension("safetensors.tmp");
        candle_core::safetensors::save(&map, &tmp).map_err(nn_err)?;
        std::fs::rename(&tmp, path)
            .map_err(|e| LearnError::Checkpoint(format!("writing {}: {e}", path.display())))
    }

    /// Reads an ensemble written by [`Ensemble::save_safetensors`] (members and layers are
    /// found by name, sizes from the tensors' shapes) and checks its shapes.
    pub fn load_safetensors(path: &std::path::Path) -> Result<Self, LearnError> {
        let bad = |why: String| LearnError::Checkpoint(format!("{}: {why}", path.display()));
        if !path.is_file() {
            return Err(bad("no such file".into()));
        }
        let map = candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(|e| bad(format!("not a safetensors file ({e})")))?;
        let vec_f32 = |t: &Tensor| {
            t.flatten_all()
                .and_then(|t| t.to_dtype(DType::F32)?.to_vec1())
        };
        let vec_f64 = |t: &Tensor| {
            t.flatten_all()
                .and_then(|t| t.to_dtype(DType::F64)?.to_vec1())
        };
        let mut members = Vec::new();
        while map.contains_key(&format!("m{}.w0", members.len())) {
            let i = members.len();
            let (mut sizes, mut weights, mut biases) = (Vec::new(), Vec::new(), Vec::new());
            while let Some(w) = map.get(&format!("m{i}.w{}", weights.len())) {
                let l = weights.len();
                let b = map
                    .get(&format!("m{i}.b{l}"))
                    .ok_or_else(|| bad(format!("m{i}.w{l} has no bias m{i}.b{l}")))?;
                let &[n_in, n_out] = w.dims() else {
                    return Err(bad(format!("m{i}.w{l} is not a matrix: {:?}", w.dims())));
                };
                if l == 0 {
                    sizes.push(n_in);
                } else if sizes[l] != n_in {
                    return Err(bad(format!(
                        "m{i}.w{l} takes {n_in} inputs, layer {} gives {}",
                        l - 1,
                        sizes[l]
                    )));
                }
                sizes.push(n_out);
                weights.push(vec_f32(w).map_err(nn_err)?);
                biases.push(vec_f32(b).map_err(nn_err)?);
            }
            members.push(Mlp {
                sizes,
                weights,
                biases,
            });
        }
        let stats = |name: &str| -> Result<Stats, LearnError> {
            let get = |what: &str| {
                let key = format!("norm.{name}.{what}");
                map.get(&key)
                    .ok_or_else(|| bad(format!("missing tensor {key}")))
                    .and_then(|t| vec_f64(t).map_err(nn_err))
            };
            Ok(Stats {
                mean: get("mean")?,
                std: get("std")?,
            })
        };
        let norm = Normaliser {
            x: stats("x")?,
            u: stats("u")?,
            dx: stats("dx")?,
        };
        let e = Self {
            nx: norm.x.mean.len(),
            nu: norm.u.mean.len(),
            members,
            norm,
        };
        e.validate().map_err(bad)?;
        Ok(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The planner's forward pass through candle's kernel repeats candle's tensors to the bit,
    /// at the planner's shapes (N = 700 rows, 250 × 250) and at odd ones.
    #[test]
    fn forward_gemm_is_candle_to_the_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for (sizes, n) in [
            (vec![25, 250, 250, 16], 700),
            (vec![25, 250, 250, 16], 1),
            (vec![3, 5, 2], 33),
            (vec![4, 7], 0),
        ] {
            let m = Mlp::random(&sizes, &mut rng);
            let x: Vec<f32> = (0..n * sizes[0])
                .map(|_| rng.random_range(-3.0..3.0))
                .collect();
            let by_candle = forward_member_candle(&m, x.clone(), n).unwrap();
            let by_gemm = m.forward_gemm(&x, n);
            assert_eq!(by_candle.len(), by_gemm.len());
            let differ = by_candle
                .iter()
                .zip(&by_gemm)
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();
            assert_eq!(differ, 0, "{sizes:?} × {n}: {differ} outputs differ");
            // The plain loop sums in another order: equal to f32 rounding only.
            let by_loop = m.forward_rust(&x, n);
            for (a, b) in by_gemm.iter().zip(&by_loop) {
                assert!((a - b).abs() <= 1e-4 * (1.0 + a.abs()), "{a} vs {b}");
            }
        }
    }
}
