//! Small dense kernels on column-major slices, without allocation.
//!
//! The stage blocks of the LCS-MPC's KKT system are 5–15 wide: a blocked GEMM's packing
//! costs more than it saves there, and every temporary matrix an allocation. These loops run
//! over the caller's buffers (element (i, j) of an r × c matrix at `j * r + i`).

#![allow(clippy::needless_range_loop)]

/// The sizes (m, n, k) of a product C (m × n) = β C + α op(A) B with inner length k.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mnk(pub usize, pub usize, pub usize);

/// C (m × n) = β C + α A B, A m × k, B k × n.
pub fn gemm_nn(mnk: Mnk, alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64]) {
    let Mnk(m, n, k) = mnk;
    debug_assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    // The inner loop runs over m: with m a constant (the LCS's sizes) it is unrolled and
    // vectorised.
    // The Riccati factorisation's products at TriFinger's sizes (nx 9, nu 6, nλ 5) with every
    // dimension constant, then by the inner length alone.
    match (m, n, k) {
        (5, 15, 5) => gemm_nn_impl(Mnk(5, 15, 5), alpha, a, b, beta, c),
        (9, 15, 5) => gemm_nn_impl(Mnk(9, 15, 5), alpha, a, b, beta, c),
        (9, 15, 9) => gemm_nn_impl(Mnk(9, 15, 9), alpha, a, b, beta, c),
        (9, 9, 6) => gemm_nn_impl(Mnk(9, 9, 6), alpha, a, b, beta, c),
        (5, 1, 5) => gemm_nn_impl(Mnk(5, 1, 5), alpha, a, b, beta, c),
        (9, 1, 9) => gemm_nn_impl(Mnk(9, 1, 9), alpha, a, b, beta, c),
        (5, 1, 15) => gemm_nn_impl(Mnk(5, 1, 15), alpha, a, b, beta, c),
        (9, 1, 15) => gemm_nn_impl(Mnk(9, 1, 15), alpha, a, b, beta, c),
        (6, 1, 9) => gemm_nn_impl(Mnk(6, 1, 9), alpha, a, b, beta, c),
        (_, _, _) => match m {
            5 => gemm_nn_impl(Mnk(5, n, k), alpha, a, b, beta, c),
            6 => gemm_nn_impl(Mnk(6, n, k), alpha, a, b, beta, c),
            9 => gemm_nn_impl(Mnk(9, n, k), alpha, a, b, beta, c),
            15 => gemm_nn_impl(Mnk(15, n, k), alpha, a, b, beta, c),
            _ => gemm_nn_impl(Mnk(m, n, k), alpha, a, b, beta, c),
        },
    }
}

#[inline(always)]
fn gemm_nn_impl(mnk: Mnk, alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64]) {
    let Mnk(m, n, k) = mnk;
    let (a, b, c) = (&a[..m * k], &b[..k * n], &mut c[..m * n]);
    for j in 0..n {
        let cj = &mut c[j * m..(j + 1) * m];
        if beta == 0.0 {
            cj.fill(0.0);
        } else if beta != 1.0 {
            cj.iter_mut().for_each(|v| *v *= beta);
        }
        for p in 0..k {
            let f = alpha * b[j * k + p];
            let ap = &a[p * m..(p + 1) * m];
            for (ci, ai) in cj.iter_mut().zip(ap) {
                *ci += f * ai;
            }
        }
    }
}

/// C (m × n) = β C + α Aᵀ B, A k × m, B k × n.
pub fn gemm_tn(mnk: Mnk, alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64]) {
    let Mnk(m, n, k) = mnk;
    debug_assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    // The inner loop is a dot product of length k (see `gemm_nn`).
    match k {
        5 => gemm_tn_impl(Mnk(m, n, 5), alpha, a, b, beta, c),
        6 => gemm_tn_impl(Mnk(m, n, 6), alpha, a, b, beta, c),
        9 => gemm_tn_impl(Mnk(m, n, 9), alpha, a, b, beta, c),
        15 => gemm_tn_impl(Mnk(m, n, 15), alpha, a, b, beta, c),
        _ => gemm_tn_impl(Mnk(m, n, k), alpha, a, b, beta, c),
    }
}

#[inline(always)]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

#[inline(always)]
fn gemm_tn_impl(mnk: Mnk, alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64]) {
    let Mnk(m, n, k) = mnk;
    let (a, b, c) = (&a[..k * m], &b[..k * n], &mut c[..m * n]);
    for j in 0..n {
        let bj = &b[j * k..(j + 1) * k];
        for i in 0..m {
            let d = dot(&a[i * k..(i + 1) * k], bj);
            let ci = &mut c[j * m + i];
            *ci = if beta == 0.0 {
                alpha * d
            } else {
                beta * *ci + alpha * d
            };
        }
    }
}

/// The upper triangle (i ≤ j) of C (n × n) += α Aᵀ B, A and B k × n (for a symmetric
/// product such as GᵀPG; mirror with [`mirror_upper`]).
pub fn gemm_tn_upper(n: usize, k: usize, alpha: f64, a: &[f64], b: &[f64], c: &mut [f64]) {
    debug_assert!(a.len() >= k * n && b.len() >= k * n && c.len() >= n * n);
    match (n, k) {
        (15, 5) => gemm_tn_upper_lanes::<15, 5, 75>(alpha, a, b, c),
        (15, 9) => gemm_tn_upper_lanes::<15, 9, 135>(alpha, a, b, c),
        (6, 5) => gemm_tn_upper_lanes::<6, 5, 30>(alpha, a, b, c),
        (6, 9) => gemm_tn_upper_lanes::<6, 9, 54>(alpha, a, b, c),
        (_, 5) => gemm_tn_upper_dots(n, 5, alpha, a, b, c),
        (_, 9) => gemm_tn_upper_dots(n, 9, alpha, a, b, c),
        _ => gemm_tn_upper_dots(n, k, alpha, a, b, c),
    }
}

/// [`gemm_tn_upper`] at sizes known when compiled (NK = N × K): column j's dot products
/// aᵢ·bⱼ (i ≤ j) side by side, one lane each. The lanes run over i (vectorised) and each sums
/// over p in order from the sum's own zero, so every element is `dot`'s sum, bit for bit.
#[inline(always)]
fn gemm_tn_upper_lanes<const N: usize, const K: usize, const NK: usize>(
    alpha: f64,
    a: &[f64],
    b: &[f64],
    c: &mut [f64],
) {
    const { assert!(NK == N * K) };
    let (a, b, c) = (&a[..NK], &b[..NK], &mut c[..N * N]);
    let mut at = [0.0; NK];
    for i in 0..N {
        for p in 0..K {
            at[p * N + i] = a[i * K + p];
        }
    }
    let zero: f64 = std::iter::empty::<f64>().sum();
    for j in 0..N {
        let bj = &b[j * K..(j + 1) * K];
        // (all N lanes: a loop of constant length; those below the diagonal are dropped)
        let mut d = [zero; N];
        for p in 0..K {
            let f = bj[p];
            for (di, ai) in d.iter_mut().zip(&at[p * N..(p + 1) * N]) {
                *di += ai * f;
            }
        }
        for (ci, di) in c[j * N..j * N + j + 1].iter_mut().zip(&d) {
            *ci += alpha * di;
        }
    }
}

#[inline(always)]
fn gemm_tn_upper_dots(n: usize, k: usize, alpha: f64, a: &[f64], b: &[f64], c: &mut [f64]) {
    let (a, b, c) = (&a[..k * n], &b[..k * n], &mut c[..n * n]);
    for j in 0..n {
        let bj = &b[j * k..(j + 1) * k];
        for i in 0..=j {
            c[j * n + i] += alpha * dot(&a[i * k..(i + 1) * k], bj);
        }
    }
}

/// Copies the upper triangle of the n × n matrix `c` onto its lower one.
pub fn mirror_upper(n: usize, c: &mut [f64]) {
    for j in 0..n {
        for i in j + 1..n {
            c[j * n + i] = c[i * n + j];
        }
    }
}

/// y (m) = β y + α A x, A m × n.
pub fn gemv_n(m: usize, n: usize, alpha: f64, a: &[f64], x: &[f64], beta: f64, y: &mut [f64]) {
    gemm_nn(Mnk(m, 1, n), alpha, a, x, beta, y);
}

/// y (n) = β y + α Aᵀ x, A m × n.
pub fn gemv_t(m: usize, n: usize, alpha: f64, a: &[f64], x: &[f64], beta: f64, y: &mut [f64]) {
    gemm_tn(Mnk(n, 1, m), alpha, a, x, beta, y);
}

/// In-place Cholesky factor L (lower triangle; the upper one is left as it was) of the
/// n × n symmetric matrix in `a`. `false` if a pivot is not positive (not positive definite).
pub fn cholesky(n: usize, a: &mut [f64]) -> bool {
    // The loops with n a constant for the LCS's sizes (see `gemm_nn`); the same operations.
    match n {
        5 => cholesky_impl(5, a),
        6 => cholesky_impl(6, a),
        9 => cholesky_impl(9, a),
        _ => cholesky_impl(n, a),
    }
}

#[inline(always)]
fn cholesky_impl(n: usize, a: &mut [f64]) -> bool {
    let a = &mut a[..n * n];
    for j in 0..n {
        let mut d = a[j * n + j];
        for p in 0..j {
            d -= a[p * n + j] * a[p * n + j];
        }
        if !(d.is_finite() && d > 0.0) {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut v = a[j * n + i];
            for p in 0..j {
                v -= a[p * n + i] * a[p * n + j];
            }
            a[j * n + i] = v / d;
        }
    }
    true
}

/// Solves L Lᵀ x = b in place (`l` from [`cholesky`]).
pub fn cholesky_solve(n: usize, l: &[f64], b: &mut [f64]) {
    match n {
        5 => cholesky_solve_impl(5, l, b),
        6 => cholesky_solve_impl(6, l, b),
        9 => cholesky_solve_impl(9, l, b),
        _ => cholesky_solve_impl(n, l, b),
    }
}

#[inline(always)]
fn cholesky_solve_impl(n: usize, l: &[f64], b: &mut [f64]) {
    let (l, b) = (&l[..n * n], &mut b[..n]);
    for i in 0..n {
        let mut v = b[i];
        for p in 0..i {
            v -= l[p * n + i] * b[p];
        }
        b[i] = v / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut v = b[i];
        for p in i + 1..n {
            v -= l[i * n + p] * b[p];
        }
        b[i] = v / l[i * n + i];
    }
}

/// The inverse of the n × n matrix `a` into `inv`, by Gauss–Jordan elimination with partial
/// pivoting (`a` is overwritten). `false` if a pivot is zero or not finite (singular).
pub fn invert(n: usize, a: &mut [f64], inv: &mut [f64]) -> bool {
    match n {
        5 => invert_impl(5, a, inv),
        6 => invert_impl(6, a, inv),
        8 => invert_impl(8, a, inv),
        _ => invert_impl(n, a, inv),
    }
}

#[inline(always)]
fn invert_impl(n: usize, a: &mut [f64], inv: &mut [f64]) -> bool {
    let (a, inv) = (&mut a[..n * n], &mut inv[..n * n]);
    inv.fill(0.0);
    for i in 0..n {
        inv[i * n + i] = 1.0;
    }
    for c in 0..n {
        let mut piv = c;
        let mut best = a[c * n + c].abs();
        for r in c + 1..n {
            let v = a[c * n + r].abs();
            if v > best {
                best = v;
                piv = r;
            }
        }
        if !(best.is_finite() && best > 0.0) {
            return false;
        }
        if piv != c {
            for j in 0..n {
                a.swap(j * n + c, j * n + piv);
                inv.swap(j * n + c, j * n + piv);
            }
        }
        let d = 1.0 / a[c * n + c];
        for j in 0..n {
            a[j * n + c] *= d;
            inv[j * n + c] *= d;
        }
        for r in 0..n {
            if r == c {
                continue;
            }
            let f = a[c * n + r];
            if f != 0.0 {
                for j in 0..n {
                    a[j * n + r] -= f * a[j * n + c];
                    inv[j * n + r] -= f * inv[j * n + c];
                }
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng};

    fn rand_mat(r: usize, c: usize, rng: &mut rand_chacha::ChaCha8Rng) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0))
    }

    fn close(a: &[f64], b: &[f64]) {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-12 * (1.0 + y.abs()), "{x} vs {y}");
        }
    }

    /// Every kernel against nalgebra on the same random matrices.
    #[test]
    fn kernels_match_nalgebra() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (m, n, k) in [(5, 15, 5), (9, 15, 9), (1, 1, 1), (6, 9, 6), (15, 15, 9)] {
            let a = rand_mat(m, k, &mut rng);
            let b = rand_mat(k, n, &mut rng);
            let mut c = rand_mat(m, n, &mut rng);
            let want = 0.5 * &c + 2.0 * &a * &b;
            gemm_nn(
                Mnk(m, n, k),
                2.0,
                a.as_slice(),
                b.as_slice(),
                0.5,
                c.as_mut_slice(),
            );
            close(c.as_slice(), want.as_slice());
            let at = rand_mat(k, m, &mut rng);
            let mut c = rand_mat(m, n, &mut rng);
            let want = -1.0 * &c + 3.0 * at.transpose() * &b;
            gemm_tn(
                Mnk(m, n, k),
                3.0,
                at.as_slice(),
                b.as_slice(),
                -1.0,
                c.as_mut_slice(),
            );
            close(c.as_slice(), want.as_slice());
        }
        // The lanes' sums are the dot products' bit for bit.
        for (n, k) in [(15, 9), (15, 5), (6, 5), (6, 9)] {
            let a = rand_mat(k, n, &mut rng);
            let b = rand_mat(k, n, &mut rng);
            let c0 = rand_mat(n, n, &mut rng);
            let (mut lanes, mut dots) = (c0.clone(), c0.clone());
            gemm_tn_upper(n, k, -1.5, a.as_slice(), b.as_slice(), lanes.as_mut_slice());
            gemm_tn_upper_dots(n, k, -1.5, a.as_slice(), b.as_slice(), dots.as_mut_slice());
            let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&lanes), bits(&dots));
        }
        for (n, k) in [(15, 9), (15, 5), (1, 3)] {
            let a = rand_mat(k, n, &mut rng);
            let b = rand_mat(k, n, &mut rng);
            let sym = rand_mat(n, n, &mut rng);
            let mut c = &sym + sym.transpose();
            let prod = a.transpose() * &b;
            let want = &c + 2.0 * (&prod + prod.transpose());
            // (AᵀB + BᵀA) through the upper triangles of both products.
            gemm_tn_upper(n, k, 2.0, a.as_slice(), b.as_slice(), c.as_mut_slice());
            gemm_tn_upper(n, k, 2.0, b.as_slice(), a.as_slice(), c.as_mut_slice());
            mirror_upper(n, c.as_mut_slice());
            close(c.as_slice(), want.as_slice());
        }
        for n in [1, 5, 6, 9] {
            let x = rand_mat(n, n, &mut rng);
            let spd = &x * x.transpose() + DMatrix::identity(n, n) * 0.1;
            let mut l = spd.clone();
            assert!(cholesky(n, l.as_mut_slice()));
            let b = rand_mat(n, 1, &mut rng);
            let mut sol = b.clone();
            cholesky_solve(n, l.as_slice(), sol.as_mut_slice());
            close(
                sol.as_slice(),
                spd.clone().cholesky().unwrap().solve(&b).as_slice(),
            );
            let mut a = x.clone();
            let mut inv = DMatrix::zeros(n, n);
            assert!(invert(n, a.as_mut_slice(), inv.as_mut_slice()));
            let want = x.clone().try_inverse().unwrap();
            for (p, q) in inv.iter().zip(want.iter()) {
                assert!((p - q).abs() < 1e-9 * (1.0 + q.abs()));
            }
        }
        // Not positive definite, singular.
        let mut indef = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!cholesky(2, indef.as_mut_slice()));
        let mut sing = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        let mut inv = DMatrix::zeros(2, 2);
        assert!(!invert(2, sing.as_mut_slice(), inv.as_mut_slice()));
    }
}
