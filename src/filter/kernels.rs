//! Inner loops of the histogram filter, written so that the compiler
//! vectorises them, with a runtime switch to AVX2 + FMA on x86-64 (other
//! targets, e.g. aarch64 with NEON, use the portable build).

/// `exp(x)` for `x` in about [−87, 88], relative error below 2·10⁻⁷, branch-free
/// so that it vectorises. Inputs below −87 give ≈ 1.6·10⁻³⁸, never a denormal.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5 · 2^23: adding and subtracting rounds to nearest.
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let bits = ((n as i32 + 127) as u32) << 23;
    p * f32::from_bits(bits)
}

/// A DESDF sample type: converts to metres.
pub trait Sample: Copy + Send + Sync {
    /// The distance in metres.
    fn metres(self) -> f32;
}
impl Sample for u16 {
    #[inline(always)]
    fn metres(self) -> f32 {
        self as f32 * 0.001
    }
}
impl Sample for f32 {
    #[inline(always)]
    fn metres(self) -> f32 {
        self
    }
}

/// `acc[j] = Σ_k |rays[k] − planes[k][j]|`, then `out[j] = exp(−acc[j] · inv_lambda)`.
/// `acc` and `out` are scratch/output of the row's length.
#[inline(always)]
fn likelihood_row_impl<T: Sample>(planes: &[&[T]], rays: &[f32], inv_lambda: f32, acc: &mut [f32], out: &mut [f32]) {
    let n = out.len();
    let acc = &mut acc[..n];
    acc.fill(0.0);
    for (p, &r) in planes.iter().zip(rays) {
        let p = &p[..n];
        for j in 0..n {
            acc[j] += (r - p[j].metres()).abs();
        }
    }
    for j in 0..n {
        out[j] = fast_exp(-acc[j] * inv_lambda);
    }
}

/// `dst[j] += w · src[j]`.
#[inline(always)]
fn axpy_impl(dst: &mut [f32], src: &[f32], w: f32) {
    let n = dst.len().min(src.len());
    let (dst, src) = (&mut dst[..n], &src[..n]);
    for j in 0..n {
        dst[j] += w * src[j];
    }
}

macro_rules! dispatch {
    ($(#[$m:meta])* pub fn $name:ident $(<$g:ident : $b:ident>)? ($($a:ident : $t:ty),*) => $imp:ident;) => {
        $(#[$m])*
        #[inline]
        pub fn $name $(<$g: $b>)? ($($a: $t),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2 $(<$g: $b>)? ($($a: $t),*) { $imp($($a),*) }
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    // SAFETY: the CPU supports the features `avx2` was compiled for.
                    unsafe { return avx2($($a),*) }
                }
            }
            $imp($($a),*)
        }
    };
}

dispatch! {
    /// One row of the likelihood: `out[j] = exp(−Σ_k |rays[k] − planes[k][j]| / λ)`
    /// with `inv_lambda = 1/λ`; `planes[k]` is the DESDF row that ray `k` is compared with.
    pub fn likelihood_row<T: Sample>(planes: &[&[T]], rays: &[f32], inv_lambda: f32, acc: &mut [f32], out: &mut [f32]) => likelihood_row_impl;
}

dispatch! {
    /// `dst[j] += w · src[j]` over the shorter of the two.
    pub fn axpy(dst: &mut [f32], src: &[f32], w: f32) => axpy_impl;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0f64;
        let mut x = -87.0f32;
        while x < 10.0 {
            let e = fast_exp(x) as f64;
            let t = (x as f64).exp();
            worst = worst.max(((e - t) / t).abs());
            x += 0.0137;
        }
        assert!(worst < 3e-7, "worst relative error {worst}");
        assert!(fast_exp(-1000.0) > 0.0 && fast_exp(-1000.0) < 1e-37);
        assert_eq!(fast_exp(0.0), 1.0);
    }

    #[test]
    fn likelihood_row_matches_scalar() {
        let a: Vec<u16> = (0..37).map(|k| (k * 271 % 10000) as u16).collect();
        let b: Vec<u16> = (0..37).map(|k| (k * 97 % 10000) as u16).collect();
        let rays = [1.5f32, 2.5];
        let mut acc = vec![0.0; 37];
        let mut out = vec![0.0; 37];
        likelihood_row(&[&a[..], &b[..]], &rays, 1.0 / 40.0, &mut acc, &mut out);
        for j in 0..37 {
            let l1 = (1.5 - a[j] as f64 * 0.001).abs() + (2.5 - b[j] as f64 * 0.001).abs();
            let want = (-l1 / 40.0).exp();
            assert!(((out[j] as f64 - want) / want).abs() < 1e-6);
        }
    }
}
