//! A lean forward-mode dual number for the RK4 sensitivities: `re + sum_i eps_i d_i` with the
//! `N` directional derivatives in a plain array.
//!
//! `num-dual`'s `DualSVec64` stores its derivative as an `Option` of a nalgebra vector, so every
//! operation branches and moves the option. With this array type, 19 instead of 22 directions
//! and the RK4 stages written in place, one stage's sensitivities went from 8.5-9.5 us to
//! 5.1-5.5 us (a timing loop over one state; the three changes were not timed apart). It carries
//! only what [`super::dynamics`] needs ([`super::Scalar`]); the tests check it against
//! `num-dual`.

use super::Scalar;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// A value with `N` directional derivatives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jet<const N: usize> {
    /// The value.
    pub re: f64,
    /// The derivatives along the seeded directions.
    pub eps: [f64; N],
}

impl<const N: usize> Jet<N> {
    /// A constant (all derivatives zero).
    #[inline(always)]
    pub fn constant(re: f64) -> Self {
        Self { re, eps: [0.0; N] }
    }

    /// The variable seeded along direction `i`.
    #[inline(always)]
    pub fn variable(re: f64, i: usize) -> Self {
        let mut eps = [0.0; N];
        eps[i] = 1.0;
        Self { re, eps }
    }
}

impl<const N: usize> Add for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: Self) -> Self {
        self.re += o.re;
        for i in 0..N {
            self.eps[i] += o.eps[i];
        }
        self
    }
}

impl<const N: usize> Sub for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: Self) -> Self {
        self.re -= o.re;
        for i in 0..N {
            self.eps[i] -= o.eps[i];
        }
        self
    }
}

impl<const N: usize> Mul for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut eps = [0.0; N];
        for i in 0..N {
            eps[i] = self.eps[i] * o.re + self.re * o.eps[i];
        }
        Self {
            re: self.re * o.re,
            eps,
        }
    }
}

impl<const N: usize> Div for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.re;
        let re = self.re * inv;
        let mut eps = [0.0; N];
        for i in 0..N {
            eps[i] = (self.eps[i] - re * o.eps[i]) * inv;
        }
        Self { re, eps }
    }
}

impl<const N: usize> Neg for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(mut self) -> Self {
        self.re = -self.re;
        for v in &mut self.eps {
            *v = -*v;
        }
        self
    }
}

impl<const N: usize> Add<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: f64) -> Self {
        self.re += o;
        self
    }
}

impl<const N: usize> Sub<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: f64) -> Self {
        self.re -= o;
        self
    }
}

impl<const N: usize> Mul<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(mut self, o: f64) -> Self {
        self.re *= o;
        for v in &mut self.eps {
            *v *= o;
        }
        self
    }
}

impl<const N: usize> Div<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn div(mut self, o: f64) -> Self {
        self.re /= o;
        for v in &mut self.eps {
            *v /= o;
        }
        self
    }
}

impl<const N: usize> Scalar for Jet<N> {
    #[inline(always)]
    fn re(&self) -> f64 {
        self.re
    }

    #[inline(always)]
    fn sin_cos(&self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        let mut ds = [0.0; N];
        let mut dc = [0.0; N];
        for i in 0..N {
            ds[i] = c * self.eps[i];
            dc[i] = -s * self.eps[i];
        }
        (Self { re: s, eps: ds }, Self { re: c, eps: dc })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::{DualNum, DualSVec64};
    use proptest::prelude::*;

    type J = Jet<2>;
    type D = DualSVec64<2>;

    fn pair(a: f64, b: f64) -> (J, J, D, D) {
        (
            J::variable(a, 0),
            J::variable(b, 1),
            D::from_re(a).derivative(0),
            D::from_re(b).derivative(1),
        )
    }

    fn same(j: J, d: D) -> bool {
        let e = d.eps.unwrap_generic(nalgebra::Const::<2>, nalgebra::U1);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-12 * (1.0 + x.abs().max(y.abs()));
        close(j.re, d.re) && close(j.eps[0], e[0]) && close(j.eps[1], e[1])
    }

    proptest! {
        /// Every operation agrees with num-dual's dual numbers (an independent implementation).
        #[test]
        fn operations_match_num_dual(a in -3.0..3.0f64, b in 0.2..3.0f64, c in -2.0..2.0f64) {
            let (ja, jb, da, db) = pair(a, b);
            prop_assert!(same(ja + jb, da + db));
            prop_assert!(same(ja - jb, da - db));
            prop_assert!(same(ja * jb, da * db));
            prop_assert!(same(ja / jb, da / db));
            prop_assert!(same(-ja, -da));
            prop_assert!(same(ja + c, da + c));
            prop_assert!(same(ja - c, da - c));
            prop_assert!(same(ja * c, da * c));
            prop_assert!(same(jb / (c.abs() + 0.5), db / (c.abs() + 0.5)));
            let ((js, jc), (ds, dc)) = ((ja * jb).sin_cos(), DualNum::sin_cos(&(da * db)));
            prop_assert!(same(js, ds) && same(jc, dc));
        }
    }
}
