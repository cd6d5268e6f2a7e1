//! A branch-free exponential for the Gaussian kernel, written so that loops over it vectorise.

const LOG2E: f64 = std::f64::consts::LOG2_E;
const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
/// 1.5 · 2^52: adding and subtracting it rounds to the nearest integer.
const SHIFTER: f64 = 6_755_399_441_055_744.0;
/// Below this, `exp` would be subnormal; the result is flushed to 0.
pub const EXP_MIN_ARG: f64 = -708.0;

/// `exp(x)` for `x ≤ 0`, within a few ulp of the correctly rounded value; 0 below
/// [`EXP_MIN_ARG`] (where the true value is under 3.3e-308); `x > 0` is treated as 0.
///
/// Cody–Waite reduction `x = n ln 2 + r`, `|r| ≤ ln2/2`, and a degree-13 Taylor polynomial
/// evaluated with fused multiply-adds (`f64::mul_add`, exactly rounded, so SIMD and scalar
/// paths give the same bits).
///
/// # Example
/// ```
/// let v = gkpca::fastexp::exp_nonpos(-1.5);
/// assert!((v - (-1.5f64).exp()).abs() <= 4.0 * f64::EPSILON * v);
/// ```
#[inline(always)]
pub fn exp_nonpos(x: f64) -> f64 {
    let x = x.clamp(EXP_MIN_ARG, 0.0);
    let t = x * LOG2E + SHIFTER;
    let n = t - SHIFTER;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p: f64 = 1.0 / 6_227_020_800.0;
    p = p.mul_add(r, 1.0 / 479_001_600.0);
    p = p.mul_add(r, 1.0 / 39_916_800.0);
    p = p.mul_add(r, 1.0 / 3_628_800.0);
    p = p.mul_add(r, 1.0 / 362_880.0);
    p = p.mul_add(r, 1.0 / 40_320.0);
    p = p.mul_add(r, 1.0 / 5_040.0);
    p = p.mul_add(r, 1.0 / 720.0);
    p = p.mul_add(r, 1.0 / 120.0);
    p = p.mul_add(r, 1.0 / 24.0);
    p = p.mul_add(r, 1.0 / 6.0);
    p = p.mul_add(r, 0.5);
    p = p.mul_add(r, 1.0);
    p = p.mul_add(r, 1.0);
    // 2^n from the rounded value's low mantissa bits (n in [-1022, 0]).
    let ni = (t.to_bits() as i64).wrapping_sub(SHIFTER.to_bits() as i64);
    let scale = f64::from_bits(((ni + 1023) as u64) << 52);
    let v = p * scale;
    if x <= EXP_MIN_ARG { 0.0 } else { v }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(0xe4), ..ProptestConfig::default() })]
        #[test]
        fn close_to_libm(x in -707.9f64..0.0) {
            let want = x.exp();
            let got = exp_nonpos(x);
            prop_assert!((got - want).abs() <= 4.0 * f64::EPSILON * want, "x={x} got={got} want={want}");
        }
    }

    #[test]
    fn edges() {
        assert_eq!(exp_nonpos(0.0), 1.0);
        assert_eq!(exp_nonpos(-0.0), 1.0);
        assert_eq!(exp_nonpos(1.0), 1.0);
        assert_eq!(exp_nonpos(-800.0), 0.0);
        assert_eq!(exp_nonpos(f64::NEG_INFINITY), 0.0);
        let a = exp_nonpos(-700.0);
        assert!(a > 0.0 && (a - (-700f64).exp()).abs() <= 4.0 * f64::EPSILON * a);
    }
}
