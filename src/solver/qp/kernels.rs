//! Dense fixed-size kernels of the Riccati recursion, on column-major arrays (`[[f64; M]; N]` is
//! N columns of length M, the layout of nalgebra's `ArrayStorage`).
//!
//! Every kernel is written as column updates `c_j += a_r b_rj`: the inner loop runs down a
//! contiguous column of fixed length, which the compiler unrolls and vectorizes, where the dot
//! products of nalgebra's `tr_mul` form a serial chain per entry. The summation order is fixed,
//! so the results do not depend on the target's vector width; each term is added by [`fma`],
//! fused where the target has FMA, so a build for a target without it (`-C
//! target-cpu=x86-64`) rounds differently in the last bits (the golden flight moved by about
//! 1e-14 m when the kernels became fused).

/// `c + a b`, fused (one rounding) where the target has FMA (`-C target-cpu=native` on the
/// project's machine), else as a product and a sum: the fused form is one instruction instead
/// of two, where the kernels' time goes.
#[inline(always)]
pub fn fma(a: f64, b: f64, c: f64) -> f64 {
    if cfg!(target_feature = "fma") {
        a.mul_add(b, c)
    } else {
        c + a * b
    }
}

/// `c += a b`: `c` is M x N, `a` is M x K, `b` is K x N. Two columns of `c` at a time (register
/// blocking: each column of `a` is loaded once for both), each entry summed in the order of
/// [`gemv_acc`], so the result is the same to the bit.
#[inline(always)]
pub fn gemm_acc<const M: usize, const K: usize, const N: usize>(
    c: &mut [[f64; M]; N],
    a: &[[f64; M]; K],
    b: &[[f64; K]; N],
) {
    let mut pairs = c.chunks_exact_mut(2).zip(b.chunks_exact(2));
    for (cc, bb) in pairs.by_ref() {
        let (c0, c1) = cc.split_at_mut(1);
        gemv2_acc::<0, M, K>(&mut c0[0], &mut c1[0], a, &bb[0], &bb[1]);
    }
    if N % 2 == 1 {
        gemv_acc(&mut c[N - 1], a, &b[N - 1]);
    }
}

/// `y0 += a x0`, `y1 += a x1` on the rows `F..M` only (the rows above are left as they are),
/// each entry summed in the order of [`gemv_acc`].
#[inline(always)]
pub fn gemv2_acc<const F: usize, const M: usize, const K: usize>(
    y0: &mut [f64; M],
    y1: &mut [f64; M],
    a: &[[f64; M]; K],
    x0: &[f64; K],
    x1: &[f64; K],
) {
    let (mut acc0, mut acc1) = (*y0, *y1);
    for ((ar, &s0), &s1) in a.iter().zip(x0).zip(x1) {
        for i in F..M {
            acc0[i] = fma(ar[i], s0, acc0[i]);
            acc1[i] = fma(ar[i], s1, acc1[i]);
        }
    }
    *y0 = acc0;
    *y1 = acc1;
}

/// `y += a x` on the rows `F..M` only, each entry summed in the order of [`gemv_acc`].
#[inline(always)]
pub fn gemv_from_acc<const F: usize, const M: usize, const K: usize>(
    y: &mut [f64; M],
    a: &[[f64; M]; K],
    x: &[f64; K],
) {
    let mut acc = *y;
    for (ar, &s) in a.iter().zip(x) {
        for i in F..M {
            acc[i] = fma(ar[i], s, acc[i]);
        }
    }
    *y = acc;
}

/// `c += a bt'`: `c` is M x N, `a` is M x K, `bt` is N x K (K columns of length N), so that
/// `c_ij += sum_r a_ir bt_jr` without forming the transpose.
/// (The factorization's reference in the tests; the factorization itself takes `Z'Z` by
/// [`gemv2_acc`] on the lower triangle.)
#[cfg(test)]
#[inline(always)]
pub fn gemm_nt_acc<const M: usize, const K: usize, const N: usize>(
    c: &mut [[f64; M]; N],
    a: &[[f64; M]; K],
    bt: &[[f64; N]; K],
) {
    for (j, cj) in c.iter_mut().enumerate() {
        let mut acc = *cj;
        for (ar, btr) in a.iter().zip(bt) {
            let s = btr[j];
            for i in 0..M {
                acc[i] = fma(ar[i], s, acc[i]);
            }
        }
        *cj = acc;
    }
}

/// `y += a x` (`a` M x K).
#[inline(always)]
pub fn gemv_acc<const M: usize, const K: usize>(y: &mut [f64; M], a: &[[f64; M]; K], x: &[f64; K]) {
    let mut acc = *y;
    for (ar, &s) in a.iter().zip(x) {
        for i in 0..M {
            acc[i] = fma(ar[i], s, acc[i]);
        }
    }
    *y = acc;
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SMatrix;

    fn m<const R: usize, const C: usize>(seed: u64) -> SMatrix<f64, R, C> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        SMatrix::from_fn(|_, _| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
    }

    #[test]
    fn kernels_match_nalgebra() {
        let a = m::<7, 5>(1);
        let b = m::<5, 3>(2);
        let c0 = m::<7, 3>(3);
        let mut c = c0.data.0;
        gemm_acc(&mut c, &a.data.0, &b.data.0);
        let want = c0 + a * b;
        assert!((SMatrix::<f64, 7, 3>::from_data(nalgebra::ArrayStorage(c)) - want).amax() < 1e-14);

        // b' (3 x 5) stored column-major is 5 columns of length 3
        let mut c2 = c0.data.0;
        gemm_nt_acc(&mut c2, &a.data.0, &b.transpose().data.0);
        let want_nt = c0 + a * b;
        assert!(
            (SMatrix::<f64, 7, 3>::from_data(nalgebra::ArrayStorage(c2)) - want_nt).amax() < 1e-14
        );

        // an even and an odd number of columns (the pairs and the last one)
        let b4 = m::<5, 4>(5);
        let c4 = m::<7, 4>(6);
        let mut c = c4.data.0;
        gemm_acc(&mut c, &a.data.0, &b4.data.0);
        let want = c4 + a * b4;
        assert!((SMatrix::<f64, 7, 4>::from_data(nalgebra::ArrayStorage(c)) - want).amax() < 1e-14);

        let x = m::<5, 1>(4);
        let mut y = [0.5; 7];
        gemv_acc(&mut y, &a.data.0, &x.data.0[0]);
        let want_v = a * x + SMatrix::<f64, 7, 1>::repeat(0.5);
        for i in 0..7 {
            assert!((y[i] - want_v[i]).abs() < 1e-14);
        }

        // rows from 3 on only: the rows above keep their value; the pair gives the same bits
        // as one column at a time
        let x1 = m::<5, 1>(7);
        let (mut y0, mut y1) = ([0.25; 7], [-0.5; 7]);
        gemv2_acc::<3, 7, 5>(&mut y0, &mut y1, &a.data.0, &x.data.0[0], &x1.data.0[0]);
        let mut z0 = [0.25; 7];
        gemv_from_acc::<3, 7, 5>(&mut z0, &a.data.0, &x.data.0[0]);
        let mut full1 = [-0.5; 7];
        gemv_acc(&mut full1, &a.data.0, &x1.data.0[0]);
        let want1 = a * x1 + SMatrix::<f64, 7, 1>::repeat(-0.5);
        for i in 0..7 {
            if i < 3 {
                assert_eq!((y0[i], y1[i], z0[i]), (0.25, -0.5, 0.25));
            } else {
                assert!((y0[i] - (want_v[i] - 0.25)).abs() < 1e-14);
                assert!((y1[i] - want1[i]).abs() < 1e-14);
                assert_eq!(y0[i].to_bits(), z0[i].to_bits());
                assert_eq!(y1[i].to_bits(), full1[i].to_bits());
            }
        }
    }
}
