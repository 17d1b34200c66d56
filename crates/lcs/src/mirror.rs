//! A reflection symmetry of an LCS and the parameters it leaves unchanged (docs/reference.md §3).
//!
//! Let M_x and M_u be signed permutations of the state and the input, each its own inverse
//! (a reflection of the world acting on coordinates), and P a permutation of the contact
//! variables with P² = I. If Θ satisfies
//!
//! ```text
//! A = M_x A M_x   B = M_x B M_u   C = M_x C P   d = M_x d
//! D = P D M_x     E = P E M_u     G = P G       H = P H P    c = P c
//! ```
//!
//! then F = G Gᵀ + s·I + H − Hᵀ = P F P as well, and the LCS is equivariant: (M_x x, M_u u)
//! steps to M_x x' with contact forces P λ. The map Θ → RΘ (the right-hand sides) is linear,
//! orthogonal and its own inverse, so ½(Θ + RΘ) is the orthogonal projection of Θ onto the
//! symmetric parameters ([`LcsMirror::symmetrize`]): a model trained with that projection after
//! every step ("tied") has no parameters in the directions the symmetry says are noise.

use nalgebra::{DMatrix, DVector};

use crate::{LcsError, LcsParams};

/// A signed permutation M, (M v)_i = sign_i · v_{index_i}, with M² = I.
#[derive(Clone, Debug, PartialEq)]
pub struct SignedPerm {
    pub index: Vec<usize>,
    pub sign: Vec<f64>,
}

impl SignedPerm {
    /// The identity on n coordinates.
    pub fn identity(n: usize) -> Self {
        Self {
            index: (0..n).collect(),
            sign: vec![1.0; n],
        }
    }

    /// A permutation without signs.
    pub fn permutation(index: Vec<usize>) -> Self {
        let n = index.len();
        Self {
            index,
            sign: vec![1.0; n],
        }
    }

    /// The signed permutation that the linear map `f` on n coordinates is, read off the images
    /// of the unit vectors; an error names the first column that is not ± a unit vector.
    pub fn of_map(n: usize, f: impl Fn(&[f64]) -> Vec<f64>) -> Result<Self, LcsError> {
        let mut index = vec![usize::MAX; n];
        let mut sign = vec![0.0; n];
        for j in 0..n {
            let mut e = vec![0.0; n];
            e[j] = 1.0;
            let col = f(&e);
            let nonzero: Vec<usize> = (0..col.len()).filter(|&i| col[i] != 0.0).collect();
            match nonzero.as_slice() {
                [i] if col.len() == n && col[*i].abs() == 1.0 => {
                    index[*i] = j;
                    sign[*i] = col[*i];
                }
                _ => {
                    return Err(LcsError::Config(format!(
                    "the map sends unit vector {j} to {col:?}, not ± a unit vector of length {n}"
                )))
                }
            }
        }
        let p = Self { index, sign };
        p.validate(n, "map")?;
        Ok(p)
    }

    pub fn len(&self) -> usize {
        self.index.len()
    }

    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// Checks that this is a signed permutation of `n` coordinates and its own inverse.
    pub fn validate(&self, n: usize, what: &str) -> Result<(), LcsError> {
        if self.index.len() != n || self.sign.len() != n {
            return Err(LcsError::Dimension(format!(
                "the {what} reflection acts on {} coordinates ({} signs), the model has {n}",
                self.index.len(),
                self.sign.len()
            )));
        }
        for i in 0..n {
            let j = self.index[i];
            if j >= n {
                return Err(LcsError::Config(format!(
                    "the {what} reflection maps coordinate {i} from {j}, beyond {n}"
                )));
            }
            if self.sign[i].abs() != 1.0 {
                return Err(LcsError::Config(format!(
                    "the {what} reflection's sign {i} is {}, not ±1",
                    self.sign[i]
                )));
            }
            if self.index[j] != i || self.sign[i] * self.sign[j] != 1.0 {
                return Err(LcsError::Config(format!(
                    "the {what} reflection is not its own inverse at coordinate {i}"
                )));
            }
        }
        Ok(())
    }

    /// M v.
    pub fn apply(&self, v: &[f64]) -> Vec<f64> {
        (0..self.len())
            .map(|i| self.sign[i] * v[self.index[i]])
            .collect()
    }
}

/// M₁ X M₂ for signed permutations (each symmetric, being its own inverse):
/// (M₁ X M₂)_ij = s₁ᵢ s₂ⱼ X[p₁ᵢ, p₂ⱼ].
fn sandwich(rows: &SignedPerm, x: &DMatrix<f64>, cols: &SignedPerm) -> DMatrix<f64> {
    DMatrix::from_fn(x.nrows(), x.ncols(), |i, j| {
        rows.sign[i] * cols.sign[j] * x[(rows.index[i], cols.index[j])]
    })
}

/// The reflection of an LCS: M_x on the state, M_u on the input, P on the contact variables.
#[derive(Clone, Debug, PartialEq)]
pub struct LcsMirror {
    pub x: SignedPerm,
    pub u: SignedPerm,
    pub lambda: SignedPerm,
}

impl LcsMirror {
    /// A reflection whose contact variables pair up as (0 1)(2 3)…, the last one its own image
    /// when nλ is odd: which learned variable is whose mirror is arbitrary, a choice that the
    /// tied training then follows.
    pub fn with_paired_lambdas(x: SignedPerm, u: SignedPerm, nl: usize) -> Self {
        let index = (0..nl)
            .map(|i| {
                if i % 2 == 0 && i + 1 < nl {
                    i + 1
                } else if i % 2 == 1 {
                    i - 1
                } else {
                    i
                }
            })
            .collect();
        Self {
            x,
            u,
            lambda: SignedPerm::permutation(index),
        }
    }

    /// Checks the three maps against the model's dimensions; P must not change signs (λ ≥ 0).
    pub fn validate(&self, p: &LcsParams) -> Result<(), LcsError> {
        let dims = p.dims();
        self.x.validate(dims.nx, "state")?;
        self.u.validate(dims.nu, "input")?;
        self.lambda.validate(dims.nl, "contact")?;
        if self.lambda.sign.iter().any(|&s| s != 1.0) {
            return Err(LcsError::Config(
                "the contact variables' reflection may only permute them (λ ≥ 0)".into(),
            ));
        }
        Ok(())
    }

    /// RΘ: the parameters of the reflected system (the module's equations, right-hand sides).
    pub fn reflect(&self, p: &LcsParams) -> Result<LcsParams, LcsError> {
        self.validate(p)?;
        let (mx, mu, pl) = (&self.x, &self.u, &self.lambda);
        let id = SignedPerm::identity(p.g.ncols());
        let vec = |m: &SignedPerm, v: &DVector<f64>| DVector::from_vec(m.apply(v.as_slice()));
        Ok(LcsParams {
            a: sandwich(mx, &p.a, mx),
            b: sandwich(mx, &p.b, mu),
            c: sandwich(mx, &p.c, pl),
            d: vec(mx, &p.d),
            dd: sandwich(pl, &p.dd, mx),
            e: sandwich(pl, &p.e, mu),
            g: sandwich(pl, &p.g, &id),
            h: sandwich(pl, &p.h, pl),
            lcp_c: vec(pl, &p.lcp_c),
            s: p.s,
            learn_c: p.learn_c,
        })
    }

    /// Θ ← ½(Θ + RΘ), the nearest symmetric parameters.
    pub fn symmetrize(&self, p: &mut LcsParams) -> Result<(), LcsError> {
        let r = self.reflect(p)?;
        let theta: Vec<f64> = p
            .theta()
            .iter()
            .zip(r.theta())
            .map(|(a, b)| 0.5 * (a + b))
            .collect();
        p.set_theta(&theta)
    }

    /// ‖Θ − RΘ‖ / (2‖Θ‖): 0 for symmetric parameters, 1 for antisymmetric ones.
    pub fn asymmetry(&self, p: &LcsParams) -> Result<f64, LcsError> {
        let r = self.reflect(p)?.theta();
        let t = p.theta();
        let diff: f64 = t.iter().zip(&r).map(|(a, b)| (a - b).powi(2)).sum();
        let norm: f64 = t.iter().map(|a| a * a).sum();
        Ok(if norm == 0.0 {
            0.0
        } else {
            0.5 * (diff / norm).sqrt()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Dataset, LcsDims, VioConfig};
    use rand::{Rng, SeedableRng};

    /// A reflection shaped like TriFinger's: x = [p (2), α, tips 3×(2)], y → −y, tips 1 ↔ 2.
    fn mirror(nl: usize) -> LcsMirror {
        let x = SignedPerm {
            index: vec![0, 1, 2, 3, 4, 7, 8, 5, 6],
            sign: vec![1.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0],
        };
        let u = SignedPerm {
            index: vec![0, 1, 4, 5, 2, 3],
            sign: vec![1.0, -1.0, 1.0, -1.0, 1.0, -1.0],
        };
        LcsMirror::with_paired_lambdas(x, u, nl)
    }

    fn dims() -> LcsDims {
        LcsDims {
            nx: 9,
            nu: 6,
            nl: 5,
        }
    }

    #[test]
    fn the_reflection_is_an_orthogonal_involution_and_symmetrize_projects() {
        let m = mirror(5);
        let p = LcsParams::random(dims(), 0.1, true, 0.5, 3);
        let r = m.reflect(&p).unwrap();
        assert_eq!(m.reflect(&r).unwrap(), p);
        let norm = |q: &LcsParams| q.theta().iter().map(|v| v * v).sum::<f64>();
        assert!((norm(&p) - norm(&r)).abs() < 1e-12);
        let mut s = p.clone();
        m.symmetrize(&mut s).unwrap();
        assert!(m.asymmetry(&s).unwrap() < 1e-15);
        assert!(m.asymmetry(&p).unwrap() > 0.3);
        // Θ − sym(Θ) is orthogonal to every symmetric parameter vector.
        let mut other = LcsParams::random(dims(), 0.1, true, 0.5, 4);
        m.symmetrize(&mut other).unwrap();
        let resid: Vec<f64> = p
            .theta()
            .iter()
            .zip(s.theta())
            .map(|(a, b)| a - b)
            .collect();
        let dot: f64 = resid.iter().zip(other.theta()).map(|(a, b)| a * b).sum();
        assert!(dot.abs() < 1e-12, "⟨Θ − sym Θ, S⟩ = {dot}");
        let mut again = s.clone();
        m.symmetrize(&mut again).unwrap();
        assert_eq!(again, s);
    }

    #[test]
    fn a_symmetric_model_steps_the_reflected_state_to_the_reflected_successor() {
        let m = mirror(5);
        let mut p = LcsParams::random(dims(), 0.1, true, 0.5, 5);
        m.symmetrize(&mut p).unwrap();
        let lcs = p.to_lcs();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let mut active = 0;
        for _ in 0..50 {
            let x: Vec<f64> = (0..9).map(|_| rng.random_range(-1.0..1.0)).collect();
            let u: Vec<f64> = (0..6).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (xn, lam) = lcs
                .predict(&DVector::from_vec(x.clone()), &DVector::from_vec(u.clone()))
                .unwrap();
            let (xr, lr) = lcs
                .predict(
                    &DVector::from_vec(m.x.apply(&x)),
                    &DVector::from_vec(m.u.apply(&u)),
                )
                .unwrap();
            let want_x = m.x.apply(xn.as_slice());
            let want_l = m.lambda.apply(lam.as_slice());
            for (a, b) in xr.iter().zip(&want_x).chain(lr.iter().zip(&want_l)) {
                assert!((a - b).abs() < 1e-9, "{a} vs {b}");
            }
            active += lam.iter().filter(|&&l| l > 1e-6).count();
        }
        assert!(
            active > 10,
            "the contact variables were active {active} times"
        );
        // The unsymmetrised model is not equivariant.
        let q = LcsParams::random(dims(), 0.1, true, 0.5, 5).to_lcs();
        let x = DVector::from_vec(vec![0.3; 9]);
        let u = DVector::from_vec(vec![0.2; 6]);
        let (xn, _) = q.predict(&x, &u).unwrap();
        let (xr, _) = q
            .predict(
                &DVector::from_vec(m.x.apply(x.as_slice())),
                &DVector::from_vec(m.u.apply(u.as_slice())),
            )
            .unwrap();
        let gap: f64 = xr
            .iter()
            .zip(m.x.apply(xn.as_slice()))
            .map(|(a, b)| (a - b).abs())
            .sum();
        assert!(gap > 1e-3);
    }

    #[test]
    fn a_symmetric_model_has_the_same_violation_loss_on_the_reflected_data() {
        let m = mirror(5);
        let mut p = LcsParams::random(dims(), 0.1, false, 0.5, 7);
        m.symmetrize(&mut p).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let (mut data, mut refl) = (Dataset::empty(9, 6), Dataset::empty(9, 6));
        for _ in 0..40 {
            let v: Vec<f64> = (0..24).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (x, u, xn) = (&v[..9], &v[9..15], &v[15..]);
            data.push(x, u, xn).unwrap();
            refl.push(&m.x.apply(x), &m.u.apply(u), &m.x.apply(xn))
                .unwrap();
        }
        let cfg = VioConfig::default();
        let l = crate::violation_loss(&p.to_lcs(), &data, &cfg).unwrap();
        let lr = crate::violation_loss(&p.to_lcs(), &refl, &cfg).unwrap();
        assert!((l - lr).abs() < 1e-9 * l.abs().max(1.0), "{l} vs {lr}");
    }

    #[test]
    fn bad_reflections_are_refused_with_their_reason() {
        let not_involution = SignedPerm::permutation(vec![1, 2, 0]);
        let e = not_involution.validate(3, "state").unwrap_err().to_string();
        assert!(e.contains("not its own inverse"), "{e}");
        let e = SignedPerm::of_map(2, |v| vec![v[0] + v[1], v[1]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("not ± a unit vector"), "{e}");
        let ok = SignedPerm::of_map(2, |v| vec![v[1], v[0]]).unwrap();
        assert_eq!(ok.index, vec![1, 0]);
        let mut m = mirror(5);
        m.lambda.sign[0] = -1.0;
        m.lambda.sign[1] = -1.0;
        let p = LcsParams::random(dims(), 0.1, false, 0.5, 9);
        let e = m.reflect(&p).unwrap_err().to_string();
        assert!(e.contains("only permute"), "{e}");
        let e = mirror(4).reflect(&p).unwrap_err().to_string();
        assert!(e.contains("contact reflection acts on 4"), "{e}");
    }
}
