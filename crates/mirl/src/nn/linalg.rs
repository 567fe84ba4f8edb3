//! The few numeric kernels the fused network needs.
//!
//! Matrix views for the products (which live in `matmul.rs`), and the
//! elementwise kernels. `tanh` is a branch-free rational approximation (the one
//! Eigen uses for `float`): on these small layers libm's `tanhf` costs more
//! than the matrix products, and this one is within a few ulp.

/// A strided matrix view: element (i, j) is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub struct MatRef<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl<'a> MatRef<'a> {
    /// A contiguous row-major `rows x cols` matrix.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self { data, rows, cols, rs: cols, cs: 1 }
    }

    /// The transpose (no copy).
    pub fn t(self) -> Self {
        Self { data: self.data, rows: self.cols, cols: self.rows, rs: self.cs, cs: self.rs }
    }

    /// Columns `start..start + cols` (no copy).
    pub fn columns(self, start: usize, cols: usize) -> Self {
        Self { data: &self.data[start * self.cs..], cols, ..self }
    }

    pub(super) fn check(&self) {
        if self.rows > 0 && self.cols > 0 {
            let last = (self.rows - 1) * self.rs + (self.cols - 1) * self.cs;
            assert!(last < self.data.len(), "matrix view out of bounds");
        }
    }
}

/// A strided mutable matrix view.
pub struct MatMut<'a> {
    pub data: &'a mut [f32],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl<'a> MatMut<'a> {
    /// A contiguous row-major `rows x cols` matrix.
    pub fn new(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        Self { data, rows, cols, rs: cols, cs: 1 }
    }

    /// A contiguous row-major matrix with row stride `rs`, from column `start`.
    pub fn strided(data: &'a mut [f32], rows: usize, cols: usize, rs: usize, start: usize) -> Self {
        Self { data: &mut data[start..], rows, cols, rs, cs: 1 }
    }
}

/// Runs `body` compiled for AVX-512 (or AVX2) where the CPU has it. Only
/// for kernels that compute no differently with wider vectors (elementwise,
/// or sums split the same way at every width), so results stay bit for bit.
#[inline(always)]
pub fn with_vectors(body: impl FnOnce()) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            #[target_feature(enable = "avx512f")]
            unsafe fn avx512(body: impl FnOnce()) {
                body()
            }
            // SAFETY: the CPU has AVX-512F, checked just above.
            return unsafe { avx512(body) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            #[target_feature(enable = "avx2")]
            unsafe fn avx2(body: impl FnOnce()) {
                body()
            }
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { avx2(body) };
        }
    }
    body()
}

/// Partial sums of [`sum_of_squares`]: four vectors of eight f64, so that
/// four independent chains hide the latency of the additions.
const SQUARE_LANES: usize = 32;

/// The sum of squares of `values`, in f64, as 32 partial sums (lane i takes
/// the entries i mod 32; each adds the rounded square) added in order at
/// the end: the same on every path, and free of long chains of dependent
/// additions.
pub fn sum_of_squares(values: &[f32]) -> f64 {
    sum_of_squares_except(values, &[])
}

/// [`sum_of_squares`] of `values` whose entries in `zeros` (ascending,
/// disjoint ranges) are known to be +0: the same bits, without reading the
/// whole blocks of 32 inside them (each lane would add +0 there, which
/// leaves a sum of squares as it is).
pub fn sum_of_squares_except(values: &[f32], zeros: &[std::ops::Range<usize>]) -> f64 {
    debug_assert!(zeros.iter().all(|z| values[z.clone()].iter().all(|v| v.to_bits() == 0)));
    let mut lanes = [0.0f64; SQUARE_LANES];
    // Each read starts at a multiple of 32, so that entry i meets lane i mod 32.
    let mut start = 0;
    for zero in zeros {
        let (skip_from, skip_to) = (zero.start.next_multiple_of(SQUARE_LANES), zero.end);
        let skip_to = skip_to - skip_to % SQUARE_LANES;
        if skip_from < skip_to {
            add_squares(&mut lanes, &values[start..skip_from]);
            start = skip_to;
        }
    }
    add_squares(&mut lanes, &values[start..]);
    lanes.iter().sum()
}

/// Adds the squares of `values` to `lanes`, entry i to lane i mod 32.
fn add_squares(lanes: &mut [f64; SQUARE_LANES], values: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F, checked just above.
        return unsafe { add_squares_avx512(lanes, values) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { add_squares_avx2(lanes, values) };
    }
    add_squares_portable(lanes, values)
}

/// [`add_squares`]'s plain loops, which the compiler turns into eight
/// vectors of four f64 (the same additions in the same order).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn add_squares_avx2(lanes: &mut [f64; SQUARE_LANES], values: &[f32]) {
    add_squares_portable(lanes, values)
}

#[inline(always)]
fn add_squares_portable(lanes: &mut [f64; SQUARE_LANES], values: &[f32]) {
    let chunks = values.chunks_exact(SQUARE_LANES);
    let rest = chunks.remainder();
    for chunk in chunks {
        for (acc, &v) in lanes.iter_mut().zip(chunk) {
            *acc += f64::from(v) * f64::from(v);
        }
    }
    for (acc, &v) in lanes.iter_mut().zip(rest) {
        *acc += f64::from(v) * f64::from(v);
    }
}

/// [`add_squares`] with its 32 lanes in four registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn add_squares_avx512(lanes: &mut [f64; SQUARE_LANES], values: &[f32]) {
    use std::arch::x86_64::{
        _mm256_loadu_ps, _mm512_add_pd, _mm512_cvtps_pd, _mm512_loadu_pd, _mm512_mul_pd,
        _mm512_storeu_pd,
    };
    let chunks = values.chunks_exact(SQUARE_LANES);
    let rest = chunks.remainder();
    // SAFETY: lanes 8v..8v + 8 of 32.
    let mut acc: [_; 4] =
        std::array::from_fn(|v| unsafe { _mm512_loadu_pd(lanes.as_ptr().add(8 * v)) });
    for chunk in chunks {
        for (v, slot) in acc.iter_mut().enumerate() {
            // SAFETY: entries 8v..8v + 8 of a chunk of 32.
            let x = _mm512_cvtps_pd(unsafe { _mm256_loadu_ps(chunk.as_ptr().add(8 * v)) });
            *slot = _mm512_add_pd(*slot, _mm512_mul_pd(x, x));
        }
    }
    for (v, &slot) in acc.iter().enumerate() {
        // SAFETY: lanes 8v..8v + 8 of 32.
        unsafe { _mm512_storeu_pd(lanes.as_mut_ptr().add(8 * v), slot) };
    }
    for (acc, &v) in lanes.iter_mut().zip(rest) {
        *acc += f64::from(v) * f64::from(v);
    }
}

/// tanh by Eigen's 13/6 rational approximation, clamped where f32 tanh is ±1.
/// Plain multiply-adds, not `mul_add`: without FMA in the compile target,
/// `mul_add` becomes a slow software call.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let mut one = [x];
    tanh_block(&mut one);
    one[0]
}

/// Eigen's coefficients: the numerator's odd powers 1..13, the
/// denominator's even powers 0..6, and where f32 tanh rounds to ±1.
const TANH_CLAMP: f32 = 7.905_311;
const TANH_P: [f32; 7] = [
    4.893_524_6e-3,
    6.372_619_3e-4,
    1.485_722_4e-5,
    5.122_297e-8,
    -8.604_672e-11,
    2.000_188e-13,
    -2.760_768_5e-16,
];
const TANH_Q: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347_1e-4, 1.198_258_4e-6];

/// [`tanh`] of `N` entries, each step over all of them before the next:
/// the steps of one entry are a chain of ~60 cycles of latency, and this
/// puts several chains side by side for the compiler to schedule (grid
/// training on an EPYC: +2 %, A/B). Each entry's operations are the same,
/// in the same order, as one at a time.
#[inline(always)]
fn tanh_block<const N: usize>(values: &mut [f32; N]) {
    let x: [f32; N] = std::array::from_fn(|i| values[i].clamp(-TANH_CLAMP, TANH_CLAMP));
    let x2: [f32; N] = std::array::from_fn(|i| x[i] * x[i]);
    let mut p = [TANH_P[6]; N];
    for c in TANH_P[..6].iter().rev() {
        for (p, x2) in p.iter_mut().zip(&x2) {
            *p = x2 * *p + c;
        }
    }
    let mut q = [TANH_Q[3]; N];
    for c in TANH_Q[..3].iter().rev() {
        for (q, x2) in q.iter_mut().zip(&x2) {
            *q = x2 * *q + c;
        }
    }
    for i in 0..N {
        values[i] = x[i] * p[i] / q[i];
    }
}

/// Entries taken together by [`tanh_block`]: four vectors of AVX2, two of
/// AVX-512.
const TANH_BLOCK: usize = 32;

/// [`tanh`] of every entry, [`TANH_BLOCK`] at a time.
#[inline(always)]
fn tanh_all(values: &mut [f32]) {
    let mut blocks = values.chunks_exact_mut(TANH_BLOCK);
    for block in &mut blocks {
        if let Ok(block) = <&mut [f32; TANH_BLOCK]>::try_from(block) {
            tanh_block(block);
        }
    }
    blocks.into_remainder().iter_mut().for_each(|v| *v = tanh(*v));
}

/// Adds `bias` to every row of a row-major `rows x bias.len()` matrix, then
/// applies `tanh` if asked (a hidden layer's output).
pub fn add_bias_tanh(values: &mut [f32], bias: &[f32], tanh_after: bool) {
    // The test outside the loops: the compiler turned it inside into a
    // masked store, which AMD's cores run slowly (6 % of a grid training
    // step, on an EPYC).
    with_vectors(
        #[inline(always)]
        || {
            for row in values.chunks_exact_mut(bias.len()) {
                row.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
                if tanh_after {
                    tanh_all(row);
                }
            }
        },
    );
}

/// `delta *= 1 - h^2`, elementwise: a gradient through the tanh whose
/// outputs are `h`.
pub fn through_tanh(delta: &mut [f32], h: &[f32]) {
    with_vectors(|| {
        for (d, &h) in delta.iter_mut().zip(h) {
            *d *= 1.0 - h * h;
        }
    });
}

/// `out = sum of the rows` of a strided `rows x out.len()` matrix (a bias gradient).
pub fn column_sums(values: &[f32], rows: usize, rs: usize, out: &mut [f32]) {
    out.fill(0.0);
    with_vectors(|| {
        for r in 0..rows {
            let row = &values[r * rs..r * rs + out.len()];
            for (o, v) in out.iter_mut().zip(row) {
                *o += v;
            }
        }
    });
}

/// Samples of N(0, 1) by Box-Muller, from uniform draws in (0, 1].
pub fn gaussian(mut uniform: impl FnMut() -> f64) -> f64 {
    let u1 = uniform().max(f64::MIN_POSITIVE);
    let u2 = uniform();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A `fan_in x fan_out` weight (row-major, as the network stores it) that
/// is orthogonal as PyTorch's `orthogonal_` makes it for its `fan_out x
/// fan_in` weight: a QR decomposition of a Gaussian matrix, signs fixed so
/// that R has a positive diagonal, scaled by `gain`.
pub fn orthogonal(
    fan_in: usize,
    fan_out: usize,
    gain: f64,
    mut uniform: impl FnMut() -> f64,
) -> Vec<f32> {
    // Orthonormalise the columns of a tall n x m Gaussian matrix (n >= m) by
    // modified Gram-Schmidt, in f64. R's diagonal is then positive by
    // construction, which is the sign convention of `orthogonal_`.
    let (n, m) = (fan_in.max(fan_out), fan_in.min(fan_out));
    let mut q: Vec<f64> = (0..n * m).map(|_| gaussian(&mut uniform)).collect();
    for j in 0..m {
        for p in 0..j {
            let dot: f64 = (0..n).map(|i| q[i * m + j] * q[i * m + p]).sum();
            for i in 0..n {
                q[i * m + j] -= dot * q[i * m + p];
            }
        }
        let norm = (0..n).map(|i| q[i * m + j].powi(2)).sum::<f64>().sqrt().max(1e-300);
        for i in 0..n {
            q[i * m + j] /= norm;
        }
    }
    // q is n x m with orthonormal columns. We need W (fan_in x fan_out):
    // if fan_in >= fan_out, W = q; else W = q^T.
    let mut w = vec![0.0f32; fan_in * fan_out];
    for r in 0..fan_in {
        for c in 0..fan_out {
            let v = if fan_in >= fan_out { q[r * m + c] } else { q[c * m + r] };
            w[r * fan_out + c] = (gain * v) as f32;
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sum_of_squares_by_hand() {
        let v: Vec<f32> = (1..=10).map(|i| i as f32).collect();
        assert_eq!(sum_of_squares(&v), 385.0); // ten of the 32 lanes
        assert_eq!(sum_of_squares(&[]), 0.0);
        assert_eq!(sum_of_squares(&[3.0]), 9.0);
        let many: Vec<f32> = (0..1001).map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.01).collect();
        let plain: f64 = many.iter().map(|&g| f64::from(g) * f64::from(g)).sum();
        assert!((sum_of_squares(&many) - plain).abs() <= 1e-12 * plain);
        // Every path the same bits, on values whose order of addition shows.
        let awkward: Vec<f32> =
            (0..1001).map(|i| (i as f32 * 0.7).sin() * 10f32.powi(i % 9 - 4)).collect();
        let portable = |v: &[f32]| {
            let mut lanes = [0.0f64; SQUARE_LANES];
            add_squares_portable(&mut lanes, v);
            lanes.iter().sum::<f64>()
        };
        for n in [0, 1, 31, 32, 33, 64, 1001] {
            let v = &awkward[..n];
            let want = portable(v).to_bits();
            assert_eq!(sum_of_squares(v).to_bits(), want, "{n}");
            let through = |kernel: unsafe fn(&mut [f64; SQUARE_LANES], &[f32])| {
                let mut lanes = [0.0f64; SQUARE_LANES];
                // SAFETY: called only where the CPU has the kernel's features.
                unsafe { kernel(&mut lanes, v) };
                lanes.iter().sum::<f64>().to_bits()
            };
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                assert_eq!(through(add_squares_avx2), want, "avx2: {n}");
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx512f") {
                assert_eq!(through(add_squares_avx512), want, "avx512: {n}");
            }
        }
    }

    #[test]
    fn sum_of_squares_except_known_zeros_is_the_same_bits() {
        // Values whose order of addition shows, zeroed in ranges that start
        // and end inside blocks of 32, on their edges, next to each other,
        // shorter than a block, and at the very end.
        let awkward: Vec<f32> =
            (0..700).map(|i| (i as f32 * 0.7).sin() * 10f32.powi(i % 9 - 4)).collect();
        let cases: [&[std::ops::Range<usize>]; 5] = [
            &[],
            &[5..90, 128..256, 256..300, 301..302, 650..700],
            &[0..64, 96..160],
            &[10..20, 33..63],
            &[31..97, 97..129, 640..699],
        ];
        for zeros in cases {
            let mut v = awkward.clone();
            for z in zeros {
                v[z.clone()].fill(0.0);
            }
            let want = sum_of_squares(&v).to_bits();
            assert_eq!(sum_of_squares_except(&v, zeros).to_bits(), want, "{zeros:?}");
        }
    }

    #[test]
    fn tanh_of_a_layer_is_tanh_of_each_entry() {
        // Rows of 70: two blocks of 32 and a remainder, with values across
        // the clamp, zeros of both signs and a NaN.
        let bias: Vec<f32> = (0..70).map(|j| j as f32 * 0.01 - 0.3).collect();
        let mut values: Vec<f32> = (0..210).map(|i| (i as f32 * 0.91).sin() * 9.0).collect();
        values[5] = -0.3 - 0.04 + 0.04; // near -bias: a zero-ish sum
        values[77] = f32::NAN;
        values[140] = -0.0;
        let want: Vec<u32> =
            values.iter().enumerate().map(|(i, &v)| tanh(v + bias[i % 70]).to_bits()).collect();
        add_bias_tanh(&mut values, &bias, true);
        let got: Vec<u32> = values.iter().map(|v| v.to_bits()).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn tanh_matches_libm() {
        let mut worst = 0.0f64;
        let mut x = -12.0f64;
        while x < 12.0 {
            let err = (f64::from(tanh(x as f32)) - x.tanh()).abs();
            worst = worst.max(err);
            x += 1e-3;
        }
        assert!(worst < 5e-7, "worst error {worst}");
        assert_eq!(tanh(0.0), 0.0);
        assert!((tanh(f32::INFINITY) - 1.0).abs() < 5e-7 && (tanh(-1e30) + 1.0).abs() < 5e-7);
    }

    #[test]
    fn orthogonal_is_orthogonal_and_scaled() {
        let mut state = 1u64;
        let mut uniform = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 + 1.0) / (1u64 << 53) as f64
        };
        for (fan_in, fan_out) in [(10, 4), (4, 10), (6, 6)] {
            let w = orthogonal(fan_in, fan_out, 2.0, &mut uniform);
            // The smaller side is orthonormal (times gain^2 = 4).
            let (outer, inner, by_rows) =
                if fan_in >= fan_out { (fan_out, fan_in, false) } else { (fan_in, fan_out, true) };
            for p in 0..outer {
                for q in 0..outer {
                    let dot: f64 = (0..inner)
                        .map(|i| {
                            let (x, y) = if by_rows {
                                (w[p * fan_out + i], w[q * fan_out + i])
                            } else {
                                (w[i * fan_out + p], w[i * fan_out + q])
                            };
                            f64::from(x) * f64::from(y)
                        })
                        .sum();
                    let expected = if p == q { 4.0 } else { 0.0 };
                    assert!((dot - expected).abs() < 1e-5, "{fan_in}x{fan_out}: {dot}");
                }
            }
        }
    }
}
