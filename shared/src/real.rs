//! A small float trait so that the maths of [`crate::calibration`] and
//! [`crate::kinematics`] is written once and runs in `f32` on the device and in
//! `f64` on the host and in the simulators (libm, no_std, no allocation).

// Index loops read like the formulas they implement.
#![allow(clippy::needless_range_loop)]

use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// The float operations the shared maths needs. Implemented for `f32` and `f64`.
pub trait Real:
    Copy
    + PartialOrd
    + core::fmt::Debug
    + Default
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// π.
    const PI: Self;
    /// Machine epsilon.
    const EPSILON: Self;
    /// Conversion from `f64` (rounds for `f32`).
    fn of(x: f64) -> Self;
    /// Conversion to `f64` (exact).
    fn f64(self) -> f64;
    /// Conversion from `f32` (exact).
    fn from_f32(x: f32) -> Self;
    /// Conversion from `i32` (exact below 2^24 for `f32`).
    fn from_i32(x: i32) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Sine (rad).
    fn sin(self) -> Self;
    /// Cosine (rad).
    fn cos(self) -> Self;
    /// Four-quadrant arc tangent of `self / x` (rad).
    fn atan2(self, x: Self) -> Self;
    /// Arc sine (rad); the argument is clamped to `[-1, 1]` first so that a
    /// rounding error never produces NaN.
    fn asin(self) -> Self;
    /// Arc cosine (rad); argument clamped to `[-1, 1]`.
    fn acos(self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// Round half away from zero.
    fn round(self) -> Self;
    /// Whether the value is neither NaN nor infinite.
    fn is_finite(self) -> bool;
    /// Clamp to `[lo, hi]`.
    #[inline]
    fn clamp_to(self, lo: Self, hi: Self) -> Self {
        if self < lo {
            lo
        } else if self > hi {
            hi
        } else {
            self
        }
    }
    /// The larger of two values (NaN-propagation is not needed here).
    #[inline]
    fn max_of(self, other: Self) -> Self {
        if other > self {
            other
        } else {
            self
        }
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const PI: Self = core::f32::consts::PI;
    const EPSILON: Self = f32::EPSILON;
    #[inline]
    fn of(x: f64) -> Self {
        x as f32
    }
    #[inline]
    fn f64(self) -> f64 {
        self as f64
    }
    #[inline]
    fn from_f32(x: f32) -> Self {
        x
    }
    #[inline]
    fn from_i32(x: i32) -> Self {
        x as f32
    }
    #[inline]
    fn sqrt(self) -> Self {
        libm::sqrtf(self)
    }
    #[inline]
    fn sin(self) -> Self {
        libm::sinf(self)
    }
    #[inline]
    fn cos(self) -> Self {
        libm::cosf(self)
    }
    #[inline]
    fn atan2(self, x: Self) -> Self {
        libm::atan2f(self, x)
    }
    #[inline]
    fn asin(self) -> Self {
        libm::asinf(self.clamp_to(-1.0, 1.0))
    }
    #[inline]
    fn acos(self) -> Self {
        libm::acosf(self.clamp_to(-1.0, 1.0))
    }
    #[inline]
    fn abs(self) -> Self {
        libm::fabsf(self)
    }
    #[inline]
    fn round(self) -> Self {
        libm::roundf(self)
    }
    #[inline]
    fn is_finite(self) -> bool {
        f32::is_finite(self)
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const PI: Self = core::f64::consts::PI;
    const EPSILON: Self = f64::EPSILON;
    #[inline]
    fn of(x: f64) -> Self {
        x
    }
    #[inline]
    fn f64(self) -> f64 {
        self
    }
    #[inline]
    fn from_f32(x: f32) -> Self {
        x as f64
    }
    #[inline]
    fn from_i32(x: i32) -> Self {
        x as f64
    }
    #[inline]
    fn sqrt(self) -> Self {
        libm::sqrt(self)
    }
    #[inline]
    fn sin(self) -> Self {
        libm::sin(self)
    }
    #[inline]
    fn cos(self) -> Self {
        libm::cos(self)
    }
    #[inline]
    fn atan2(self, x: Self) -> Self {
        libm::atan2(self, x)
    }
    #[inline]
    fn asin(self) -> Self {
        libm::asin(self.clamp_to(-1.0, 1.0))
    }
    #[inline]
    fn acos(self) -> Self {
        libm::acos(self.clamp_to(-1.0, 1.0))
    }
    #[inline]
    fn abs(self) -> Self {
        libm::fabs(self)
    }
    #[inline]
    fn round(self) -> Self {
        libm::round(self)
    }
    #[inline]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
}

/// A 3-vector.
pub type V3<T> = [T; 3];
/// A 3x3 matrix, row-major.
pub type M3<T> = [[T; 3]; 3];

/// Dot product.
#[inline]
pub fn dot<T: Real>(a: &V3<T>, b: &V3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product `a × b`.
#[inline]
pub fn cross<T: Real>(a: &V3<T>, b: &V3<T>) -> V3<T> {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Euclidean norm.
#[inline]
pub fn norm<T: Real>(a: &V3<T>) -> T {
    dot(a, a).sqrt()
}

/// `m · v`.
#[inline]
pub fn mat_vec<T: Real>(m: &M3<T>, v: &V3<T>) -> V3<T> {
    [dot(&m[0], v), dot(&m[1], v), dot(&m[2], v)]
}

/// `mᵀ · v`.
#[inline]
pub fn mat_t_vec<T: Real>(m: &M3<T>, v: &V3<T>) -> V3<T> {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}

/// `a · b`.
#[inline]
pub fn mat_mul<T: Real>(a: &M3<T>, b: &M3<T>) -> M3<T> {
    let mut out = [[T::ZERO; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, o) in row.iter_mut().enumerate() {
            *o = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    out
}

/// `mᵀ`.
#[inline]
pub fn transpose<T: Real>(m: &M3<T>) -> M3<T> {
    [
        [m[0][0], m[1][0], m[2][0]],
        [m[0][1], m[1][1], m[2][1]],
        [m[0][2], m[1][2], m[2][2]],
    ]
}

/// The 3x3 identity.
#[inline]
pub fn identity3<T: Real>() -> M3<T> {
    [
        [T::ONE, T::ZERO, T::ZERO],
        [T::ZERO, T::ONE, T::ZERO],
        [T::ZERO, T::ZERO, T::ONE],
    ]
}

/// Solve `a x = b` for an `N`x`N` system by Gaussian elimination with partial
/// pivoting (in place, no allocation). Returns `None` if a pivot is below
/// `tiny` times the largest absolute entry of `a` (singular for our purposes).
pub fn solve<T: Real, const N: usize>(
    mut a: [[T; N]; N],
    mut b: [T; N],
    tiny: T,
) -> Option<[T; N]> {
    let mut scale = T::ZERO;
    for row in a.iter() {
        for &x in row.iter() {
            if !x.is_finite() {
                return None;
            }
            scale = scale.max_of(x.abs());
        }
    }
    if scale == T::ZERO {
        return None;
    }
    for k in 0..N {
        let mut p = k;
        for i in k + 1..N {
            if a[i][k].abs() > a[p][k].abs() {
                p = i;
            }
        }
        if a[p][k].abs() <= tiny * scale {
            return None;
        }
        a.swap(k, p);
        b.swap(k, p);
        for i in k + 1..N {
            let f = a[i][k] / a[k][k];
            if f != T::ZERO {
                for j in k..N {
                    let akj = a[k][j];
                    a[i][j] -= f * akj;
                }
                let bk = b[k];
                b[i] -= f * bk;
            }
        }
    }
    let mut x = [T::ZERO; N];
    for k in (0..N).rev() {
        let mut s = b[k];
        for j in k + 1..N {
            s -= a[k][j] * x[j];
        }
        x[k] = s / a[k][k];
    }
    Some(x)
}

/// Determinant of an `N`x`N` matrix by Gaussian elimination with partial pivoting.
pub fn det<T: Real, const N: usize>(mut a: [[T; N]; N]) -> T {
    let mut d = T::ONE;
    for k in 0..N {
        let mut p = k;
        for i in k + 1..N {
            if a[i][k].abs() > a[p][k].abs() {
                p = i;
            }
        }
        if a[p][k] == T::ZERO {
            return T::ZERO;
        }
        if p != k {
            a.swap(k, p);
            d = -d;
        }
        d *= a[k][k];
        for i in k + 1..N {
            let f = a[i][k] / a[k][k];
            for j in k..N {
                let akj = a[k][j];
                a[i][j] -= f * akj;
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solve_hand_system() {
        // 2x + y = 5, x + 3y = 10 → y = 3, x = 1 (by substitution: x = 10 − 3y,
        // 20 − 6y + y = 5 → y = 3).
        let x = solve([[2.0f64, 1.0], [1.0, 3.0]], [5.0, 10.0], 1e-12).unwrap();
        assert!((x[0] - 1.0).abs() < 1e-12 && (x[1] - 3.0).abs() < 1e-12);
        assert!(solve([[1.0f64, 2.0], [2.0, 4.0]], [1.0, 2.0], 1e-12).is_none());
        // det [[1,2],[3,4]] = 4 − 6 = −2.
        assert!((det([[1.0f64, 2.0], [3.0, 4.0]]) + 2.0).abs() < 1e-12);
        assert!((det([[0.0f32, 1.0], [1.0, 0.0]]) + 1.0).abs() < 1e-6);
    }
}
