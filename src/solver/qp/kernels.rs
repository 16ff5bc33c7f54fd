//! Dense fixed-size kernels of the Riccati recursion, on column-major arrays (`[[f64; M]; N]` is
//! N columns of length M, the layout of nalgebra's `ArrayStorage`).
//!
//! Every kernel is written as column updates `c_j += a_r b_rj`: the inner loop runs down a
//! contiguous column of fixed length, which the compiler unrolls and vectorizes, where the dot
//! products of nalgebra's `tr_mul` form a serial chain per entry. The summation order is fixed,
//! so the results do not depend on the target's vector width.

/// `c += a b`: `c` is M x N, `a` is M x K, `b` is K x N.
#[inline(always)]
pub fn gemm_acc<const M: usize, const K: usize, const N: usize>(
    c: &mut [[f64; M]; N],
    a: &[[f64; M]; K],
    b: &[[f64; K]; N],
) {
    for (cj, bj) in c.iter_mut().zip(b) {
        gemv_acc(cj, a, bj);
    }
}

/// `c += a bt'`: `c` is M x N, `a` is M x K, `bt` is N x K (K columns of length N), so that
/// `c_ij += sum_r a_ir bt_jr` without forming the transpose.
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
                acc[i] += ar[i] * s;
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
            acc[i] += ar[i] * s;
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

        let x = m::<5, 1>(4);
        let mut y = [0.5; 7];
        gemv_acc(&mut y, &a.data.0, &x.data.0[0]);
        let want_v = a * x + SMatrix::<f64, 7, 1>::repeat(0.5);
        for i in 0..7 {
            assert!((y[i] - want_v[i]).abs() < 1e-14);
        }
    }
}
