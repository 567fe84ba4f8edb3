//! The engine's matrix product, written for its small matrices.
//!
//! The products of an A2C update are tiny (16 x 64 times 64 x 64 in a
//! rollout step), and a BLAS-style kernel spends as long packing them as
//! multiplying. Here every entry of `c = a * b` is one chain of fused
//! multiply-adds over the inner index in order, from +0:
//! `c_ij = fma(a_i(k-1), b_(k-1)j, ... fma(a_i0, b_0j, 0))`. The vector
//! kernels keep a tile of `c` in registers and read `b` in place: AVX-512
//! 4 rows x 64 columns (16 or 8 rows when there is one vector of columns),
//! AVX2 6 x 16 (12 or 8 x 8), one generic tile over both; the portable
//! kernel runs the same chains a row at a time. As
//! the chains are the same, so are the bits: on every CPU, at every vector
//! width, with or without hardware FMA (Rust's `mul_add` is fused anywhere).

use std::cell::RefCell;

use super::linalg::{MatMut, MatRef};

/// Fewer output columns than this fill less than one AVX-512 vector (two
/// of AVX2's): such a product of many rows runs as its transpose.
const NARROW: usize = 16;

thread_local! {
    /// `b` copied row-major when it is not (a transposed weight).
    static PACKED: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// `c = a * b`, each entry one fused multiply-add chain over the inner
/// index in order (see the module documentation). `c` must have unit column
/// stride and rows that do not overlap.
pub fn matmul(a: MatRef<'_>, b: MatRef<'_>, c: MatMut<'_>) {
    assert!(a.cols == b.rows && a.rows == c.rows && b.cols == c.cols, "matmul shape mismatch");
    a.check();
    b.check();
    assert!(c.cs == 1, "matmul writes rows with unit column stride");
    if c.rows > 0 && c.cols > 0 {
        let last = (c.rows - 1) * c.rs + c.cols - 1;
        assert!(last < c.data.len(), "matmul output out of bounds");
        assert!(c.rs >= c.cols || c.rows == 1, "matmul output rows overlap");
    }
    if c.rows == 0 || c.cols == 0 {
        return;
    }
    if c.cols < NARROW && c.rows >= 2 * NARROW && a.rs == 1 {
        // A few columns of many rows (a head's weight gradient, h^T delta):
        // the transpose c^T = b^T a^T fills whole vectors, and its right-hand
        // side a^T has unit column stride. Its entries are the same chains
        // (fma(b, a, .) is fma(a, b, .)), copied back.
        let (m, n) = (c.rows, c.cols);
        return PACKED.with_borrow_mut(|ct| {
            ct.clear();
            ct.resize(n * m, 0.0);
            let a_t = MatRef { data: a.data, rows: a.cols, cols: m, rs: a.cs, cs: 1 };
            dispatch(b.t(), a_t, MatMut::new(ct, n, m));
            for (i, row) in c.data.chunks_mut(c.rs).take(m).enumerate() {
                for (j, v) in row[..n].iter_mut().enumerate() {
                    *v = ct[j * m + i];
                }
            }
        });
    }
    if b.cs == 1 {
        return dispatch(a, b, c);
    }
    PACKED.with_borrow_mut(|packed| {
        transpose_into(b, packed);
        dispatch(a, MatRef::new(packed, b.rows, b.cols), c);
    });
}

/// `b` copied into `out` row-major. A transposed row-major matrix (unit row
/// stride: the weights of the backward pass) is copied a source row at a
/// time; any other view in blocks of 16 x 16.
fn transpose_into(b: MatRef<'_>, out: &mut Vec<f32>) {
    const BLOCK: usize = 16;
    let (k, n) = (b.rows, b.cols);
    out.clear();
    out.resize(k * n, 0.0);
    if b.rs == 1 {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU has AVX (checked just above); b.check() and
            // the resize above put every index it touches inside b.data
            // and out.
            return unsafe { transpose_avx(b, out) };
        }
        // Column j of b is b.data[j * cs..][..k], contiguous (b.check()).
        for j in 0..n {
            let column = &b.data[j * b.cs..j * b.cs + k];
            for (row, &v) in out.chunks_exact_mut(n).zip(column) {
                row[j] = v;
            }
        }
        return;
    }
    for p0 in (0..k).step_by(BLOCK) {
        for j0 in (0..n).step_by(BLOCK) {
            for j in j0..(j0 + BLOCK).min(n) {
                for p in p0..(p0 + BLOCK).min(k) {
                    out[p * n + j] = b.data[p * b.rs + j * b.cs]; // in bounds: b.check()
                }
            }
        }
    }
}

/// [`transpose_into`]'s copy of a view with unit row stride, by 8 x 8
/// blocks moved through registers (a scattered store per entry took about
/// as long as the product it prepared); the edges entry by entry.
///
/// # Safety
/// The CPU has AVX; `b.rs == 1`, `b.check()` holds, and `out` is
/// `b.rows x b.cols`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn transpose_avx(b: MatRef<'_>, out: &mut [f32]) {
    use std::arch::x86_64::{
        _mm256_loadu_ps, _mm256_permute2f128_ps, _mm256_shuffle_ps, _mm256_storeu_ps,
        _mm256_unpackhi_ps, _mm256_unpacklo_ps,
    };
    let (k, n, cs) = (b.rows, b.cols, b.cs);
    let (k8, n8) = (k / 8 * 8, n / 8 * 8);
    let (src, dst) = (b.data.as_ptr(), out.as_mut_ptr());
    // SAFETY (every access below): column j of b, entries p < k, is at
    // src[j * cs + p] with j < n (b.check()); out[p * n + j] with p < k and
    // j < n lies inside out's k * n entries.
    unsafe {
        for j0 in (0..n8).step_by(8) {
            for p0 in (0..k8).step_by(8) {
                let r: [_; 8] =
                    std::array::from_fn(|q| _mm256_loadu_ps(src.add((j0 + q) * cs + p0)));
                // Pairs, then quads, then halves: the classic 8 x 8 transpose.
                let t0 = _mm256_unpacklo_ps(r[0], r[1]);
                let t1 = _mm256_unpackhi_ps(r[0], r[1]);
                let t2 = _mm256_unpacklo_ps(r[2], r[3]);
                let t3 = _mm256_unpackhi_ps(r[2], r[3]);
                let t4 = _mm256_unpacklo_ps(r[4], r[5]);
                let t5 = _mm256_unpackhi_ps(r[4], r[5]);
                let t6 = _mm256_unpacklo_ps(r[6], r[7]);
                let t7 = _mm256_unpackhi_ps(r[6], r[7]);
                let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                let rows = [
                    _mm256_permute2f128_ps::<0x20>(u0, u4),
                    _mm256_permute2f128_ps::<0x20>(u1, u5),
                    _mm256_permute2f128_ps::<0x20>(u2, u6),
                    _mm256_permute2f128_ps::<0x20>(u3, u7),
                    _mm256_permute2f128_ps::<0x31>(u0, u4),
                    _mm256_permute2f128_ps::<0x31>(u1, u5),
                    _mm256_permute2f128_ps::<0x31>(u2, u6),
                    _mm256_permute2f128_ps::<0x31>(u3, u7),
                ];
                for (q, row) in rows.into_iter().enumerate() {
                    _mm256_storeu_ps(dst.add((p0 + q) * n + j0), row);
                }
            }
        }
        let edge = |p: usize, j: usize| *dst.add(p * n + j) = *src.add(j * cs + p);
        for j in 0..n {
            let first_p = if j < n8 { k8 } else { 0 };
            for p in first_p..k {
                edge(p, j);
            }
        }
    }
}

/// The fastest kernel this CPU runs; `b` has unit column stride.
fn dispatch(a: MatRef<'_>, b: MatRef<'_>, c: MatMut<'_>) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above); `matmul`
            // checked that every index of a, b and c the kernel touches lies
            // inside its slice.
            return unsafe { kernels::avx512(a, b, c) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA, checked just above; as above.
            return unsafe { kernels::avx2(a, b, c) };
        }
    }
    portable(a, b, c)
}

/// Row by row: `c_i = 0`, then `c_i = fma(a_ip, b_p, c_i)` for p in order.
#[inline(always)]
fn portable(a: MatRef<'_>, b: MatRef<'_>, c: MatMut<'_>) {
    let (n, k) = (c.cols, a.cols);
    for i in 0..c.rows {
        let row = &mut c.data[i * c.rs..i * c.rs + n];
        row.fill(0.0);
        for p in 0..k {
            let x = a.data[i * a.rs + p * a.cs];
            let b_row = &b.data[p * b.rs..p * b.rs + n];
            for (acc, &y) in row.iter_mut().zip(b_row) {
                *acc = x.mul_add(y, *acc);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod kernels {
    //! Register tiles of `c`, written once over a vector type
    //! ([`Lanes`]): AVX-512 (16 lanes, 32 registers) and AVX2 (8 lanes, 16
    //! registers).
    use std::arch::x86_64::{__m256, __m512};

    use super::super::simd::Lanes;
    use super::{MatMut, MatRef};

    /// Where a tile sits in `c` (at `c`, row stride `c_rs`): rows
    /// `i..i + R`, columns `j..j + width`.
    #[derive(Clone, Copy)]
    struct Tile {
        i: usize,
        j: usize,
        width: usize,
        c: *mut f32,
        c_rs: usize,
    }

    /// How an instruction set cuts `c` into tiles.
    struct Shape {
        /// Rows of an ordinary tile.
        rows: usize,
        /// Vectors of columns of a tile.
        vectors: usize,
        /// Rows of a tall tile (one vector of columns: a row of `b` is
        /// loaded once for more rows of `a`), and a shorter one for the rest.
        tall: [usize; 2],
    }

    /// Walks `c` in tiles of `shape`, calling `tile(rows, vectors, at)`.
    #[inline(always)]
    unsafe fn tiles<L: Lanes>(
        c: MatMut<'_>,
        shape: Shape,
        mut tile: impl FnMut(usize, usize, Tile),
    ) {
        let (m, n) = (c.rows, c.cols);
        let c_ptr = c.data.as_mut_ptr();
        let mut j = 0;
        while j < n {
            let width = (n - j).min(L::N * shape.vectors);
            let vectors = width.div_ceil(L::N);
            let mut i = 0;
            while i < m {
                let rows = if vectors == 1 && m - i >= shape.tall[1] {
                    if m - i >= shape.tall[0] { shape.tall[0] } else { shape.tall[1] }
                } else {
                    (m - i).min(shape.rows)
                };
                tile(rows, vectors, Tile { i, j, width, c: c_ptr, c_rs: c.rs });
                i += rows;
            }
            j += width;
        }
    }

    /// Tiles of up to 4 x 64 over `c` (16 or 8 x 16 for one vector of
    /// columns), each a register block.
    ///
    /// # Safety
    /// The CPU has AVX-512F; `b.cs == 1`, `c.cs == 1`, and every index of
    /// the three views lies inside its slice.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512(a: MatRef<'_>, b: MatRef<'_>, c: MatMut<'_>) {
        type L = __m512;
        let shape = Shape { rows: 4, vectors: 4, tall: [16, 8] };
        // SAFETY: `tiles` gives tiles inside c; the caller's guarantee
        // covers the rest.
        unsafe {
            tiles::<L>(c, shape, |rows, vectors, at| match (rows, vectors) {
                (16, _) => tile::<L, 16, 1>(&a, &b, at),
                (8, _) => tile::<L, 8, 1>(&a, &b, at),
                (4, 4) => tile::<L, 4, 4>(&a, &b, at),
                (4, 3) => tile::<L, 4, 3>(&a, &b, at),
                (4, 2) => tile::<L, 4, 2>(&a, &b, at),
                (4, _) => tile::<L, 4, 1>(&a, &b, at),
                (3, 4) => tile::<L, 3, 4>(&a, &b, at),
                (3, 3) => tile::<L, 3, 3>(&a, &b, at),
                (3, 2) => tile::<L, 3, 2>(&a, &b, at),
                (3, _) => tile::<L, 3, 1>(&a, &b, at),
                (2, 4) => tile::<L, 2, 4>(&a, &b, at),
                (2, 3) => tile::<L, 2, 3>(&a, &b, at),
                (2, 2) => tile::<L, 2, 2>(&a, &b, at),
                (2, _) => tile::<L, 2, 1>(&a, &b, at),
                (_, 4) => tile::<L, 1, 4>(&a, &b, at),
                (_, 3) => tile::<L, 1, 3>(&a, &b, at),
                (_, 2) => tile::<L, 1, 2>(&a, &b, at),
                (_, _) => tile::<L, 1, 1>(&a, &b, at),
            })
        }
    }

    /// Tiles of up to 6 x 16 over `c` (12 or 8 x 8 for one vector of columns):
    /// twelve accumulators of the sixteen registers, as in BLIS's AVX2
    /// kernel.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA; `b.cs == 1`, `c.cs == 1`, and every index
    /// of the three views lies inside its slice.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2(a: MatRef<'_>, b: MatRef<'_>, c: MatMut<'_>) {
        type L = __m256;
        let shape = Shape { rows: 6, vectors: 2, tall: [12, 8] };
        // SAFETY: as in `avx512`.
        unsafe {
            tiles::<L>(c, shape, |rows, vectors, at| match (rows, vectors) {
                (12, _) => tile::<L, 12, 1>(&a, &b, at),
                (8, _) => tile::<L, 8, 1>(&a, &b, at),
                (6, 2) => tile::<L, 6, 2>(&a, &b, at),
                (6, _) => tile::<L, 6, 1>(&a, &b, at),
                (5, 2) => tile::<L, 5, 2>(&a, &b, at),
                (5, _) => tile::<L, 5, 1>(&a, &b, at),
                (4, 2) => tile::<L, 4, 2>(&a, &b, at),
                (4, _) => tile::<L, 4, 1>(&a, &b, at),
                (3, 2) => tile::<L, 3, 2>(&a, &b, at),
                (3, _) => tile::<L, 3, 1>(&a, &b, at),
                (2, 2) => tile::<L, 2, 2>(&a, &b, at),
                (2, _) => tile::<L, 2, 1>(&a, &b, at),
                (_, 2) => tile::<L, 1, 2>(&a, &b, at),
                (_, _) => tile::<L, 1, 1>(&a, &b, at),
            })
        }
    }

    /// One `R x width` tile, `width` in `N (V - 1) + 1 ..= N V`.
    ///
    /// # Safety
    /// As [`avx512`] or [`avx2`] for `L`, and the tile lies inside `c`.
    #[inline(always)]
    unsafe fn tile<L: Lanes, const R: usize, const V: usize>(
        a: &MatRef<'_>,
        b: &MatRef<'_>,
        at: Tile,
    ) {
        // SAFETY: the caller's guarantee.
        unsafe {
            if at.width == L::N * V {
                tile_of::<L, R, V, false>(a, b, at)
            } else {
                tile_of::<L, R, V, true>(a, b, at)
            }
        }
    }

    /// [`tile`], its last vector masked if `PARTIAL` (a mask held in a
    /// register is one accumulator fewer in AVX2's sixteen).
    ///
    /// # Safety
    /// As [`tile`].
    #[inline(always)]
    unsafe fn tile_of<L: Lanes, const R: usize, const V: usize, const PARTIAL: bool>(
        a: &MatRef<'_>,
        b: &MatRef<'_>,
        at: Tile,
    ) {
        let tail = at.width - L::N * (V - 1);
        let (a_ptr, b_ptr) = (a.data.as_ptr(), b.data.as_ptr());
        // SAFETY (every access below): rows i..i + R of a and columns
        // j..j + width of b and c are inside their slices by the caller's
        // guarantee; the last vector's lanes past `width` are masked off.
        unsafe {
            let mask = L::mask(tail);
            let mut acc = [[L::zero(); V]; R];
            for p in 0..a.cols {
                let b_row = b_ptr.add(p * b.rs + at.j);
                let mut bv = [L::zero(); V];
                for (v, slot) in bv.iter_mut().enumerate() {
                    *slot = if PARTIAL && v + 1 == V {
                        L::load_masked(b_row.add(L::N * v), mask)
                    } else {
                        L::load(b_row.add(L::N * v))
                    };
                }
                for (r, acc_row) in acc.iter_mut().enumerate() {
                    let x = L::splat(*a_ptr.add((at.i + r) * a.rs + p * a.cs));
                    for (slot, &y) in acc_row.iter_mut().zip(&bv) {
                        *slot = L::fma(x, y, *slot);
                    }
                }
            }
            for (r, acc_row) in acc.iter().enumerate() {
                let out = at.c.add((at.i + r) * at.c_rs + at.j);
                for (v, &value) in acc_row.iter().enumerate() {
                    if PARTIAL && v + 1 == V {
                        value.store_first(out.add(L::N * v), tail, mask);
                    } else {
                        value.store(out.add(L::N * v));
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: u64) -> Vec<f32> {
        let mut state = seed;
        (0..len)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 4.0
            })
            .collect()
    }

    #[test]
    fn a_product_by_hand() {
        // a = [[1, 2, 3], [4, 5, 6]], b = [[1, 0], [0, 1], [1, 1]]
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let b = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
        let mut c = [f32::NAN; 4];
        matmul(MatRef::new(&a, 2, 3), MatRef::new(&b, 3, 2), MatMut::new(&mut c, 2, 2));
        assert_eq!(c, [4.0, 5.0, 10.0, 11.0]);
        // a^T a (3 x 3): a transposed left-hand side.
        let mut d = [0.0; 9];
        matmul(MatRef::new(&a, 2, 3).t(), MatRef::new(&a, 2, 3), MatMut::new(&mut d, 3, 3));
        assert_eq!(d, [17.0, 22.0, 27.0, 22.0, 29.0, 36.0, 27.0, 36.0, 45.0]);
        // a a^T (2 x 2): a transposed right-hand side (packed).
        let mut e = [0.0; 4];
        matmul(MatRef::new(&a, 2, 3), MatRef::new(&a, 2, 3).t(), MatMut::new(&mut e, 2, 2));
        assert_eq!(e, [14.0, 32.0, 32.0, 77.0]);
        // Every other column of a (a view with neither stride 1): [[1, 3], [4, 6]].
        let odd = MatRef { data: &a, rows: 2, cols: 2, rs: 3, cs: 2 };
        let mut g = [0.0; 4];
        matmul(MatRef::new(&[1.0, 0.0, 0.0, 1.0], 2, 2), odd, MatMut::new(&mut g, 2, 2));
        assert_eq!(g, [1.0, 3.0, 4.0, 6.0]);
        // Columns 1..3 of a into columns 1..3 of a 2 x 4 output.
        let eye = [1.0, 0.0, 0.0, 1.0];
        let mut f = [9.0; 8];
        let view = MatRef::new(&a, 2, 3).columns(1, 2);
        matmul(view, MatRef::new(&eye, 2, 2), MatMut::strided(&mut f, 2, 2, 4, 1));
        assert_eq!(f, [9.0, 2.0, 3.0, 9.0, 9.0, 5.0, 6.0, 9.0]);
    }

    #[test]
    fn each_entry_is_one_fused_chain_in_order() {
        // 1 + 2^-24 squared is 1 + 2^-23 + 2^-48: a fused multiply-add keeps
        // the 2^-48 that a separate multiply rounds away, so the chain's
        // result tells fused from unfused and the order of the chain.
        let x = 1.0 + f32::EPSILON / 2.0;
        let a = [x, -1.0];
        let b = [x, 1.0 + f32::EPSILON];
        let mut c = [0.0];
        matmul(MatRef::new(&a, 1, 2), MatRef::new(&b, 2, 1), MatMut::new(&mut c, 1, 1));
        let first = x.mul_add(x, 0.0);
        assert_eq!(c[0], (-1.0f32).mul_add(1.0 + f32::EPSILON, first));
    }

    type Kernel = fn(MatRef<'_>, MatRef<'_>, MatMut<'_>);

    /// Each vector kernel this CPU runs, called directly (`matmul` picks
    /// only the widest).
    fn kernels_of_this_cpu() -> Vec<(&'static str, Kernel)> {
        let mut found: Vec<(&'static str, Kernel)> = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F; the test's views are in bounds.
                found.push(("avx512", |a, b, c| unsafe { kernels::avx512(a, b, c) }));
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU has AVX2 and FMA; as above.
                found.push(("avx2", |a, b, c| unsafe { kernels::avx2(a, b, c) }));
            }
        }
        found
    }

    #[test]
    fn every_kernel_gives_the_same_bits_as_the_portable_one() {
        let sizes = [1, 2, 3, 4, 5, 6, 7, 15, 16, 17, 33, 64, 65, 80, 129];
        let mut seed = 1;
        for &m in &sizes {
            for &n in &sizes {
                for &k in &[1, 5, 64, 80, 259] {
                    seed += 1;
                    let a = values(m * k, seed);
                    let b = values(k * n, seed + 1000);
                    let views = [
                        (MatRef::new(&a, m, k), MatRef::new(&b, k, n)),
                        (MatRef::new(&a, k, m).t(), MatRef::new(&b, n, k).t()),
                    ];
                    for (av, bv) in views {
                        let mut got = vec![f32::NAN; m * n];
                        matmul(av, bv, MatMut::new(&mut got, m, n));
                        let mut want = vec![f32::NAN; m * n];
                        let mut packed = Vec::new();
                        transpose_into(bv, &mut packed);
                        for (p, j) in (0..k).flat_map(|p| (0..n).map(move |j| (p, j))) {
                            assert_eq!(packed[p * n + j], bv.data[p * bv.rs + j * bv.cs]);
                        }
                        let packed_b = MatRef::new(&packed, k, n);
                        portable(av, packed_b, MatMut::new(&mut want, m, n));
                        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(&got), bits(&want), "{m} x {k} x {n}");
                        for (name, kernel) in kernels_of_this_cpu() {
                            let mut each = vec![f32::NAN; m * n];
                            kernel(av, packed_b, MatMut::new(&mut each, m, n));
                            assert_eq!(bits(&each), bits(&want), "{name}: {m} x {k} x {n}");
                        }
                        let naive: f64 = (0..k)
                            .map(|p| f64::from(av.data[p * av.cs]) * f64::from(packed[p * n]))
                            .sum();
                        assert!((f64::from(got[0]) - naive).abs() < 1e-4 * (1.0 + naive.abs()));
                    }
                }
            }
        }
    }
}
