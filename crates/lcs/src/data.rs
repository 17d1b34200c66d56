//! Transitions (x, u, x') and validated data sets of them, stored flat for fast batch losses.

use nalgebra::DVector;
use rand::seq::SliceRandom;
use rand::SeedableRng;

use crate::{LcsDims, LcsError};

/// One transition of the system: state x, input u, next state x'.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub x: DVector<f64>,
    pub u: DVector<f64>,
    pub x_next: DVector<f64>,
}

impl Transition {
    pub fn new(x: &[f64], u: &[f64], x_next: &[f64]) -> Self {
        Self {
            x: DVector::from_column_slice(x),
            u: DVector::from_column_slice(u),
            x_next: DVector::from_column_slice(x_next),
        }
    }
}

/// A validated set of transitions with common dimensions and only finite values.
///
/// Rows are stored contiguously (`x` is N·nx, `u` is N·nu, `x_next` is N·nx).
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    nx: usize,
    nu: usize,
    x: Vec<f64>,
    u: Vec<f64>,
    x_next: Vec<f64>,
}

fn check_finite(what: &str, k: usize, v: &[f64]) -> Result<(), LcsError> {
    match v.iter().position(|a| !a.is_finite()) {
        Some(i) => Err(LcsError::NonFinite(format!(
            "transition {k}: {what}[{i}] = {}",
            v[i]
        ))),
        None => Ok(()),
    }
}

impl Dataset {
    /// An empty data set for states of size `nx` and inputs of size `nu`.
    pub fn empty(nx: usize, nu: usize) -> Self {
        Self {
            nx,
            nu,
            x: vec![],
            u: vec![],
            x_next: vec![],
        }
    }

    /// A data set of `transitions`, all with state size `nx` and input size `nu`.
    pub fn new(nx: usize, nu: usize, transitions: &[Transition]) -> Result<Self, LcsError> {
        let mut d = Self::empty(nx, nu);
        for t in transitions {
            d.push(t.x.as_slice(), t.u.as_slice(), t.x_next.as_slice())?;
        }
        Ok(d)
    }

    /// A data set of `transitions`; the first one fixes the dimensions, every other must
    /// match them.
    pub fn from_transitions(transitions: &[Transition]) -> Result<Self, LcsError> {
        let Some(first) = transitions.first() else {
            return Err(LcsError::Dimension(
                "no transitions to build a data set from".into(),
            ));
        };
        Self::new(first.x.len(), first.u.len(), transitions)
    }

    /// Appends one transition, checking its dimensions and values.
    pub fn push(&mut self, x: &[f64], u: &[f64], x_next: &[f64]) -> Result<(), LcsError> {
        let k = self.len();
        for (what, v, n) in [
            ("x", x, self.nx),
            ("u", u, self.nu),
            ("x'", x_next, self.nx),
        ] {
            if v.len() != n {
                return Err(LcsError::Dimension(format!(
                    "transition {k}: {what} has length {}, expected {n}",
                    v.len()
                )));
            }
            check_finite(what, k, v)?;
        }
        self.x.extend_from_slice(x);
        self.u.extend_from_slice(u);
        self.x_next.extend_from_slice(x_next);
        Ok(())
    }

    /// Appends every transition of `other` (same dimensions).
    pub fn append(&mut self, other: &Dataset) -> Result<(), LcsError> {
        if (other.nx, other.nu) != (self.nx, self.nu) {
            return Err(LcsError::Dimension(format!(
                "appending data with nx = {}, nu = {} to data with nx = {}, nu = {}",
                other.nx, other.nu, self.nx, self.nu
            )));
        }
        self.x.extend_from_slice(&other.x);
        self.u.extend_from_slice(&other.u);
        self.x_next.extend_from_slice(&other.x_next);
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.x.len() / self.nx.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    pub fn nx(&self) -> usize {
        self.nx
    }

    pub fn nu(&self) -> usize {
        self.nu
    }

    pub fn x(&self, k: usize) -> &[f64] {
        &self.x[k * self.nx..(k + 1) * self.nx]
    }

    pub fn u(&self, k: usize) -> &[f64] {
        &self.u[k * self.nu..(k + 1) * self.nu]
    }

    pub fn x_next(&self, k: usize) -> &[f64] {
        &self.x_next[k * self.nx..(k + 1) * self.nx]
    }

    pub fn transition(&self, k: usize) -> Transition {
        Transition {
            x: DVector::from_column_slice(self.x(k)),
            u: DVector::from_column_slice(self.u(k)),
            x_next: DVector::from_column_slice(self.x_next(k)),
        }
    }

    /// The transitions with the given indices, in that order.
    pub fn subset(&self, indices: &[usize]) -> Self {
        let mut d = Self::empty(self.nx, self.nu);
        for &k in indices {
            d.x.extend_from_slice(self.x(k));
            d.u.extend_from_slice(self.u(k));
            d.x_next.extend_from_slice(self.x_next(k));
        }
        d
    }

    /// A seeded random split into (training, held-out) with `round(fraction · N)` held out.
    pub fn split(&self, fraction: f64, seed: u64) -> Result<(Self, Self), LcsError> {
        if !(0.0..1.0).contains(&fraction) {
            return Err(LcsError::Config(format!(
                "held-out fraction must be in [0, 1), found {fraction}"
            )));
        }
        let mut idx: Vec<usize> = (0..self.len()).collect();
        idx.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
        let n_out = (fraction * self.len() as f64).round() as usize;
        let (out, keep) = idx.split_at(n_out);
        Ok((self.subset(keep), self.subset(out)))
    }

    /// Checks that the data fit an LCS of dimensions `dims`.
    pub fn check_dims(&self, dims: LcsDims) -> Result<(), LcsError> {
        if self.nx != dims.nx || self.nu != dims.nu {
            return Err(LcsError::Dimension(format!(
                "data have nx = {}, nu = {}; the LCS has nx = {}, nu = {}",
                self.nx, self.nu, dims.nx, dims.nu
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_transitions_are_named() {
        let mut d = Dataset::empty(2, 1);
        d.push(&[0.0, 1.0], &[0.5], &[1.0, 1.0]).unwrap();
        let e = d.push(&[0.0, f64::NAN], &[0.5], &[1.0, 1.0]).unwrap_err();
        assert!(matches!(e, LcsError::NonFinite(_)));
        assert!(e.to_string().contains("transition 1: x[1] = NaN"), "{e}");
        let e = d
            .push(&[0.0, 1.0], &[f64::INFINITY], &[1.0, 1.0])
            .unwrap_err();
        assert!(e.to_string().contains("u[0] = inf"), "{e}");
        let e = d.push(&[0.0, 1.0], &[0.5], &[1.0]).unwrap_err();
        assert!(matches!(e, LcsError::Dimension(_)));
        assert!(e.to_string().contains("x' has length 1, expected 2"), "{e}");
        assert_eq!(d.len(), 1);
        let e = d
            .check_dims(LcsDims {
                nx: 3,
                nu: 1,
                nl: 2,
            })
            .unwrap_err();
        assert!(e.to_string().contains("nx = 3"), "{e}");
    }

    #[test]
    fn new_takes_dimensions_from_the_first_transition() {
        let t = Transition::new(&[1.0, 2.0], &[0.0], &[3.0, 4.0]);
        let d = Dataset::from_transitions(&[t.clone(), t.clone()]).unwrap();
        assert_eq!((d.len(), d.nx(), d.nu()), (2, 2, 1));
        assert_eq!(d.transition(1), t);
        let bad = Transition::new(&[1.0], &[0.0], &[3.0]);
        let e = Dataset::from_transitions(&[t, bad]).unwrap_err();
        assert!(
            e.to_string()
                .contains("transition 1: x has length 1, expected 2"),
            "{e}"
        );
        assert!(Dataset::from_transitions(&[]).is_err());
        assert!(Dataset::new(3, 1, &[Transition::new(&[1.0], &[0.0], &[3.0])]).is_err());
    }

    #[test]
    fn split_is_seeded_and_disjoint() {
        let mut d = Dataset::empty(1, 1);
        for k in 0..10 {
            d.push(&[k as f64], &[0.0], &[0.0]).unwrap();
        }
        let (a, b) = d.split(0.2, 3).unwrap();
        let (a2, b2) = d.split(0.2, 3).unwrap();
        assert_eq!((a.len(), b.len()), (8, 2));
        assert_eq!((&a, &b), (&a2, &b2));
        let mut all: Vec<f64> = (0..8)
            .map(|k| a.x(k)[0])
            .chain((0..2).map(|k| b.x(k)[0]))
            .collect();
        all.sort_by(f64::total_cmp);
        assert_eq!(all, (0..10).map(|k| k as f64).collect::<Vec<_>>());
        assert!(d.split(1.0, 0).is_err());
        let mut e = a.clone();
        e.append(&b).unwrap();
        assert_eq!(e.len(), 10);
        assert!(e.append(&Dataset::empty(2, 1)).is_err());
    }
}
