//! Vectors of f32 lanes behind one trait, so that a kernel is written once
//! for AVX-512 and AVX2 (the matrix product's tiles, the sparse layer's row
//! sums). Each method is one instruction where it is inlined into a
//! function compiled for its instruction set (`#[target_feature]`), and
//! only called there.

use std::arch::x86_64::{
    __m256, __m256i, __m512, _mm_castps_pd, _mm_movehl_ps, _mm_store_sd, _mm_store_ss,
    _mm_storeu_ps, _mm256_add_ps, _mm256_castps256_ps128, _mm256_extractf128_ps, _mm256_fmadd_ps,
    _mm256_loadu_ps, _mm256_loadu_si256, _mm256_maskload_ps, _mm256_mul_ps, _mm256_set1_ps,
    _mm256_setzero_ps, _mm256_storeu_ps, _mm512_add_ps, _mm512_fmadd_ps, _mm512_loadu_ps,
    _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps, _mm512_mul_ps, _mm512_set1_ps, _mm512_setzero_ps,
    _mm512_storeu_ps,
};

/// A vector of f32 lanes and the few operations the kernels need. Every
/// method is `#[inline(always)]` and only called from functions compiled
/// for the vector's instruction set, so each is one instruction there.
pub(super) trait Lanes: Copy {
    /// Lanes in one vector.
    const N: usize;
    /// Which lanes a partial vector covers.
    type Mask: Copy;
    /// The first `n` lanes (`1..=N`).
    unsafe fn mask(n: usize) -> Self::Mask;
    unsafe fn zero() -> Self;
    unsafe fn splat(x: f32) -> Self;
    unsafe fn load(p: *const f32) -> Self;
    /// The masked lanes from `p`, the others 0 (and not read).
    unsafe fn load_masked(p: *const f32, mask: Self::Mask) -> Self;
    unsafe fn store(self, p: *mut f32);
    /// The first `n` lanes (`mask` is `mask(n)`) to `p`; nothing past them
    /// is written.
    unsafe fn store_first(self, p: *mut f32, n: usize, mask: Self::Mask);
    /// `a * b + c`, rounded once.
    unsafe fn fma(a: Self, b: Self, c: Self) -> Self;
    unsafe fn add(a: Self, b: Self) -> Self;
    unsafe fn mul(a: Self, b: Self) -> Self;
}

impl Lanes for __m512 {
    const N: usize = 16;
    type Mask = u16;
    #[inline(always)]
    unsafe fn mask(n: usize) -> u16 {
        if n >= 16 { u16::MAX } else { (1u16 << n) - 1 }
    }
    #[inline(always)]
    unsafe fn zero() -> Self {
        unsafe { _mm512_setzero_ps() }
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self {
        unsafe { _mm512_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        unsafe { _mm512_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn load_masked(p: *const f32, mask: u16) -> Self {
        unsafe { _mm512_maskz_loadu_ps(mask, p) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        unsafe { _mm512_storeu_ps(p, self) }
    }
    #[inline(always)]
    unsafe fn store_first(self, p: *mut f32, _n: usize, mask: u16) {
        unsafe { _mm512_mask_storeu_ps(p, mask, self) }
    }
    #[inline(always)]
    unsafe fn fma(a: Self, b: Self, c: Self) -> Self {
        unsafe { _mm512_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn add(a: Self, b: Self) -> Self {
        unsafe { _mm512_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: Self, b: Self) -> Self {
        unsafe { _mm512_mul_ps(a, b) }
    }
}

/// All ones then all zeros: eight lanes from `8 - n` are the first `n`.
static AVX2_MASKS: [i32; 16] = [-1, -1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0];

impl Lanes for __m256 {
    const N: usize = 8;
    type Mask = __m256i;
    #[inline(always)]
    unsafe fn mask(n: usize) -> __m256i {
        // SAFETY: 8 - min(n, 8) is in 0..=8: eight of the sixteen entries.
        unsafe { _mm256_loadu_si256(AVX2_MASKS.as_ptr().add(8 - n.min(8)).cast()) }
    }
    #[inline(always)]
    unsafe fn zero() -> Self {
        unsafe { _mm256_setzero_ps() }
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self {
        unsafe { _mm256_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        unsafe { _mm256_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn load_masked(p: *const f32, mask: __m256i) -> Self {
        unsafe { _mm256_maskload_ps(p, mask) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        unsafe { _mm256_storeu_ps(p, self) }
    }
    /// By plain stores of 4, 2 and 1 lanes as `n` needs them: AMD's cores
    /// run a masked store (`vmaskmovps`) slowly (a narrow head's product,
    /// 16 x 64 x 1, stored its 16 outputs in longer than its 64 steps).
    #[inline(always)]
    unsafe fn store_first(self, p: *mut f32, n: usize, _mask: __m256i) {
        unsafe {
            let (mut low, mut at) = (_mm256_castps256_ps128(self), 0);
            if n >= 8 {
                return _mm256_storeu_ps(p, self);
            }
            if n & 4 != 0 {
                _mm_storeu_ps(p, low);
                low = _mm256_extractf128_ps::<1>(self);
                at = 4;
            }
            if n & 2 != 0 {
                _mm_store_sd(p.add(at).cast(), _mm_castps_pd(low));
                low = _mm_movehl_ps(low, low);
                at += 2;
            }
            if n & 1 != 0 {
                _mm_store_ss(p.add(at), low);
            }
        }
    }
    #[inline(always)]
    unsafe fn fma(a: Self, b: Self, c: Self) -> Self {
        unsafe { _mm256_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn add(a: Self, b: Self) -> Self {
        unsafe { _mm256_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: Self, b: Self) -> Self {
        unsafe { _mm256_mul_ps(a, b) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `store_first` of `n` lanes for each `n`, through `L`'s instruction
    /// set: the first `n` entries are the vector's, the rest untouched.
    fn check_store_first<L: Lanes>(store: unsafe fn(&[f32], &mut [f32], usize)) {
        let lanes: Vec<f32> = (0..L::N).map(|l| l as f32 + 1.0).collect();
        for n in 1..=L::N {
            let mut out = vec![f32::NAN; 2 * L::N];
            // SAFETY: the caller checked the CPU; `out` has room past n.
            unsafe { store(&lanes, &mut out[1..], n) };
            assert!(out[0].is_nan(), "{n} lanes: wrote before the start");
            assert_eq!(out[1..=n], lanes[..n], "{n} lanes");
            assert!(out[n + 1..].iter().all(|v| v.is_nan()), "{n} lanes: wrote past them");
        }
    }

    #[target_feature(enable = "avx2")]
    unsafe fn store_avx2(lanes: &[f32], out: &mut [f32], n: usize) {
        unsafe { __m256::load(lanes.as_ptr()).store_first(out.as_mut_ptr(), n, __m256::mask(n)) }
    }

    #[target_feature(enable = "avx512f")]
    unsafe fn store_avx512(lanes: &[f32], out: &mut [f32], n: usize) {
        unsafe { __m512::load(lanes.as_ptr()).store_first(out.as_mut_ptr(), n, __m512::mask(n)) }
    }

    #[test]
    fn storing_the_first_lanes_writes_those_and_nothing_else() {
        // Each instruction set this CPU has (the kernels run only there).
        if std::arch::is_x86_feature_detected!("avx2") {
            check_store_first::<__m256>(store_avx2);
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            check_store_first::<__m512>(store_avx512);
        }
    }
}
