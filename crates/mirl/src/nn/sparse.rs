//! The first layer from the observation's few informative entries.
//!
//! Observations are mostly one value: the grid view is zeros but for the
//! robot, the fruits and the task (at most 13 of 259 entries); the
//! egocentric view is its "blocked" border (ones) and a few fruits. A dense
//! first layer multiplies every entry, forward and backward, and is by far
//! the largest product of an update. Here each input column of a batch has a
//! *default*, its majority value among 0 and 1, and only the entries that
//! differ from it are touched:
//!
//! - forward: `out_r = sum_k d_k w_k + sum_{x_rk != d_k} (x_rk - d_k) w_k`,
//!   the first sum once per batch;
//! - backward: `g_k = d_k sum_r delta_r + sum_{x_rk != d_k} (x_rk - d_k) delta_r`,
//!   the first sum being the bias gradient.
//!
//! This is the same function as the dense product up to summation order,
//! and deterministic: the defaults are a function of the batch, sums run in
//! a fixed order, and the vector width only splits the columns (so the bits
//! are the same on every machine).

use super::linalg::with_vectors;

/// Entries of a sparse matrix in one order: the other coordinate of each
/// (a column for a row's entries, a row for a column's) and its value.
#[derive(Debug, Clone, Default)]
struct Entries {
    index: Vec<u32>,
    value: Vec<f32>,
}

impl Entries {
    fn clear(&mut self) {
        self.index.clear();
        self.value.clear();
    }

    fn len(&self) -> usize {
        self.index.len()
    }

    fn push(&mut self, index: usize, value: f32) {
        self.index.push(index as u32);
        self.value.push(value);
    }
}

/// The entries of a batch that differ from their column's default.
#[derive(Debug, Clone, Default)]
pub struct SparseBatch {
    /// Input length d.
    d: usize,
    /// Rows in the batch.
    rows: usize,
    /// Each column's default: 0 or 1.
    defaults: Vec<f32>,
    /// The columns whose default is 1, ascending, each with a value of 1
    /// (the forward's base sum takes them as they are).
    ones: Entries,
    /// Row r's entries, `(column, x - default)`, at `row_starts[r]..row_starts[r + 1]`.
    entries: Entries,
    row_starts: Vec<usize>,
    /// The same entries by column, `(row, x - default)`, at `column_starts[k]..`.
    by_column: Entries,
    column_starts: Vec<usize>,
    /// Scratch: ones per column while reading, next slot per column while
    /// indexing, the forward's base row.
    counts: Vec<u32>,
    next: Vec<usize>,
    base: Vec<f32>,
    /// Scratch of `read_parts`: the columns whose default a part has
    /// otherwise (the differences of its defaults from the batch's).
    changed: Entries,
    /// Zeros, as many as columns (to list the defaults that are 1).
    zeros: Vec<f32>,
}

/// A part whose defaults differ from its batch's in more than one column of
/// this many is scanned again rather than patched (a patch checks each
/// changed column of each row alone, a scan 8 or 16 columns at once).
const RESCAN_BEYOND: usize = 8;

impl SparseBatch {
    /// Reads a `rows x d` batch, row-major.
    pub fn read(&mut self, x: &[f32], d: usize) {
        assert!(d > 0 && x.len().is_multiple_of(d), "sparse batch is not a whole number of rows");
        assert!(
            d <= u32::MAX as usize && x.len() / d <= u32::MAX as usize,
            "sparse batch too large"
        );
        let rows = x.len() / d;
        self.d = d;
        self.rows = rows;
        let counts = &mut self.counts;
        counts.clear();
        counts.resize(d, 0);
        let (defaults, entries, row_starts) =
            (&mut self.defaults, &mut self.entries, &mut self.row_starts);
        with_vectors(
            #[inline(always)]
            || {
                for row in x.chunks_exact(d) {
                    for (count, &v) in counts.iter_mut().zip(row) {
                        *count += u32::from(v == 1.0);
                    }
                }
                defaults.clear();
                defaults.extend(counts.iter().map(|&n| majority(n, rows)));
            },
        );
        entries.clear();
        row_starts.clear();
        row_starts.push(0);
        for row in x.chunks_exact(d) {
            push_differences(row, defaults, entries);
            row_starts.push(entries.len());
        }
        self.collect_ones();
    }

    /// Reads a `rows x d` batch whose rows are, in order, exactly those of
    /// `parts` (each read from its rows): the same result as
    /// [`SparseBatch::read`] of `x`. The column counts add up; a part whose
    /// defaults are the batch's brings its entries as they are. In a part
    /// with other defaults only the entries of the columns whose default
    /// changed change: each row is its part's entries with those columns
    /// read again (the egocentric view's parts nearly all differ, in about
    /// 8 of 900 columns), or, when many columns changed, scanned again.
    pub fn read_parts(&mut self, parts: &[SparseBatch], x: &[f32], d: usize) {
        let rows: usize = parts.iter().map(|p| p.rows).sum();
        let whole = parts.iter().all(|p| p.d == d && p.counts.len() == d);
        if !whole || x.len() != rows * d {
            return self.read(x, d);
        }
        self.d = d;
        self.rows = rows;
        self.counts.clear();
        self.counts.resize(d, 0);
        for part in parts {
            for (total, &n) in self.counts.iter_mut().zip(&part.counts) {
                *total += n;
            }
        }
        self.defaults.clear();
        self.defaults.extend(self.counts.iter().map(|&n| majority(n, rows)));
        self.entries.clear();
        self.row_starts.clear();
        self.row_starts.push(0);
        let mut first_row = 0;
        for part in parts {
            self.changed.clear();
            push_differences(&part.defaults, &self.defaults, &mut self.changed);
            if self.changed.len() == 0 {
                let offset = self.entries.len();
                self.entries.index.extend_from_slice(&part.entries.index);
                self.entries.value.extend_from_slice(&part.entries.value);
                self.row_starts.extend(part.row_starts[1..].iter().map(|&s| offset + s));
            } else {
                let part_rows = &x[first_row * d..(first_row + part.rows) * d];
                if self.changed.len() * RESCAN_BEYOND > d {
                    for row in part_rows.chunks_exact(d) {
                        push_differences(row, &self.defaults, &mut self.entries);
                        self.row_starts.push(self.entries.len());
                    }
                } else {
                    for (r, row) in part_rows.chunks_exact(d).enumerate() {
                        let span = part.row_starts[r]..part.row_starts[r + 1];
                        let index = &part.entries.index[span.clone()];
                        let value = &part.entries.value[span];
                        let (entries, defaults) = (&mut self.entries, &self.defaults);
                        patch_row(row, index, value, &self.changed.index, defaults, entries);
                        self.row_starts.push(self.entries.len());
                    }
                }
            }
            first_row += part.rows;
        }
        self.collect_ones();
    }

    /// The columns whose default is 1, from the defaults.
    fn collect_ones(&mut self) {
        // The differences of the defaults from zeros: (k, 1) where it is 1.
        self.zeros.resize(self.d, 0.0);
        self.ones.clear();
        push_differences(&self.defaults, &self.zeros[..self.d], &mut self.ones);
    }

    /// `out = x * w[:, columns]`, `w` being `d x width` row-major and `out`
    /// `rows x columns.len()` with row stride `out_stride`.
    pub fn forward(
        &mut self,
        w: &[f32],
        columns: std::ops::Range<usize>,
        out: &mut [f32],
        out_stride: usize,
    ) {
        let (d, rows, n) = (self.d, self.rows, columns.len());
        assert!(d > 0 && w.len().is_multiple_of(d), "sparse forward: weight is not d x width");
        let width = w.len() / d;
        assert!(columns.end <= width, "sparse forward: columns outside the weight");
        assert!(n <= out_stride, "sparse forward: output rows overlap");
        assert!(
            rows == 0 || out.len() >= (rows - 1) * out_stride + n,
            "sparse forward: output is not rows x columns"
        );
        let w = &w[columns.start..];
        let base = &mut self.base;
        base.clear();
        base.resize(n, 0.0);
        let ones = &self.ones;
        weighted_sums(Sums {
            index: &ones.index,
            value: &ones.value,
            starts: &[0, ones.len()],
            matrix: w,
            stride: width,
            base: None,
            takes_base: None,
            out: base,
            out_stride: n,
            width: n,
        });
        weighted_sums(Sums {
            index: &self.entries.index,
            value: &self.entries.value,
            starts: &self.row_starts[..rows + 1],
            matrix: w,
            stride: width,
            base: (!ones.index.is_empty()).then_some(&base[..]),
            takes_base: None,
            out,
            out_stride,
            width: n,
        });
    }

    /// `g = x^T * delta`, with `delta` `rows x width` and `delta_sum` its
    /// column sums (the bias gradient, computed by the caller).
    pub fn weight_gradient(&mut self, delta: &[f32], delta_sum: &[f32], g: &mut [f32]) {
        let (d, rows, width) = (self.d, self.rows, delta_sum.len());
        assert_eq!(delta.len(), rows * width, "sparse gradient: delta is not rows x width");
        assert_eq!(g.len(), d * width, "sparse gradient: gradient is not d x width");
        self.index_by_column();
        weighted_sums(Sums {
            index: &self.by_column.index,
            value: &self.by_column.value,
            starts: &self.column_starts,
            matrix: delta,
            stride: width,
            base: Some(delta_sum),
            takes_base: Some(&self.defaults),
            out: g,
            out_stride: width,
            width,
        });
    }

    /// The columns that [`SparseBatch::weight_gradient`] left at +0: no
    /// entry and a default of 0 (ascending; valid after that call).
    pub fn untouched_columns(&self) -> impl Iterator<Item = usize> + '_ {
        assert_eq!(self.column_starts.len(), self.d + 1, "untouched columns before a gradient");
        let starts = &self.column_starts;
        (0..self.d).filter(move |&k| starts[k] == starts[k + 1] && self.defaults[k] == 0.0)
    }

    /// Sorts the entries by column (rows ascending within one), by counting.
    fn index_by_column(&mut self) {
        let d = self.d;
        self.column_starts.clear();
        self.column_starts.resize(d + 1, 0);
        for &k in &self.entries.index {
            self.column_starts[k as usize + 1] += 1;
        }
        for k in 0..d {
            self.column_starts[k + 1] += self.column_starts[k];
        }
        let next = &mut self.next;
        next.clear();
        next.extend_from_slice(&self.column_starts[..d]);
        let n = self.entries.len();
        let by_column = &mut self.by_column;
        by_column.index.clear();
        by_column.index.resize(n, 0);
        by_column.value.clear();
        by_column.value.resize(n, 0.0);
        for r in 0..self.rows {
            for e in self.row_starts[r]..self.row_starts[r + 1] {
                let k = self.entries.index[e] as usize;
                by_column.index[next[k]] = r as u32;
                by_column.value[next[k]] = self.entries.value[e];
                next[k] += 1;
            }
        }
    }
}

/// Appends a row's differences from `defaults` to `out`, given its
/// differences `(index, value)` from other defaults that disagree only in
/// the `changed` columns (ascending): the entries of the other columns as
/// they are, and those columns read again from `row`. The same entries, in
/// the same order, as [`push_differences`] of `row` against `defaults`.
fn patch_row(
    row: &[f32],
    index: &[u32],
    value: &[f32],
    changed: &[u32],
    defaults: &[f32],
    out: &mut Entries,
) {
    // Written in place into room for every entry, then cut to length.
    let start = out.len();
    let room = start + index.len() + changed.len();
    out.index.resize(room, 0);
    out.value.resize(room, 0.0);
    let (out_index, out_value) = (&mut out.index[start..], &mut out.value[start..]);
    let mut len = 0;
    // Written whatever it is, kept if it differs (no branch to mispredict).
    let read_again = |k: u32, index: &mut [u32], value: &mut [f32], len: &mut usize| {
        let (x, d) = (row[k as usize], defaults[k as usize]);
        index[*len] = k;
        value[*len] = x - d;
        *len += usize::from(x != d);
    };
    let mut next = 0;
    'entries: for (&i, &v) in index.iter().zip(value) {
        while let Some(&k) = changed.get(next).filter(|&&k| k <= i) {
            next += 1;
            read_again(k, out_index, out_value, &mut len);
            if k == i {
                continue 'entries; // its entry under the old default is dropped
            }
        }
        out_index[len] = i;
        out_value[len] = v;
        len += 1;
    }
    for &k in &changed[next..] {
        read_again(k, out_index, out_value, &mut len);
    }
    out.index.truncate(start + len);
    out.value.truncate(start + len);
}

/// A column's default from how many of its `rows` entries are 1: 1 if
/// more than half, else 0.
fn majority(ones: u32, rows: usize) -> f32 {
    if 2 * ones as usize > rows { 1.0 } else { 0.0 }
}

/// Appends `(k, row[k] - defaults[k])` for every k where they differ
/// (`!=`, so a NaN counts as different), k ascending.
#[inline(always)]
fn push_differences(row: &[f32], defaults: &[f32], out: &mut Entries) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F, checked just above.
        return unsafe { push_differences_avx512(row, defaults, out) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("popcnt")
    {
        // SAFETY: the CPU has AVX2 and POPCNT, checked just above.
        return unsafe { push_differences_avx2(row, defaults, out) };
    }
    push_differences_portable(row, defaults, out)
}

/// [`push_differences`] branch-free over blocks of 64, so that a random mix
/// costs no mispredictions.
#[inline(always)]
fn push_differences_portable(row: &[f32], defaults: &[f32], out: &mut Entries) {
    for (block, (xs, ds)) in row.chunks(64).zip(defaults.chunks(64)).enumerate() {
        let mut mask = 0u64;
        for (j, (x, d)) in xs.iter().zip(ds).enumerate() {
            mask |= u64::from(x != d) << j;
        }
        while mask != 0 {
            let j = mask.trailing_zeros() as usize;
            out.push(block * 64 + j, xs[j] - ds[j]);
            mask &= mask - 1;
        }
    }
}

/// [`push_differences`] by one vector compare per 16 entries; the
/// differences and their columns of a block are compressed in registers
/// and stored whole into reserved space (a compressing store to memory is
/// slow on many CPUs), a block without any skipped at once.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn push_differences_avx512(row: &[f32], defaults: &[f32], out: &mut Entries) {
    use std::arch::x86_64::{
        _CMP_NEQ_UQ, _mm512_add_epi32, _mm512_mask_cmp_ps_mask, _mm512_maskz_compress_epi32,
        _mm512_maskz_compress_ps, _mm512_maskz_loadu_ps, _mm512_set1_epi32, _mm512_setr_epi32,
        _mm512_storeu_epi32, _mm512_storeu_ps, _mm512_sub_ps,
    };
    let n = row.len().min(defaults.len());
    let lane_index = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let mut start = 0;
    while start < n {
        let lanes = (n - start).min(16);
        let live: u16 = if lanes == 16 { u16::MAX } else { (1u16 << lanes) - 1 };
        // SAFETY: the masked loads read only lanes below `lanes`, which lie
        // inside both slices (start + lanes <= n).
        let (x, d, differ) = unsafe {
            let x = _mm512_maskz_loadu_ps(live, row.as_ptr().add(start));
            let d = _mm512_maskz_loadu_ps(live, defaults.as_ptr().add(start));
            (x, d, _mm512_mask_cmp_ps_mask::<_CMP_NEQ_UQ>(live, x, d))
        };
        if differ != 0 {
            let len = out.len();
            out.index.reserve(16);
            out.value.reserve(16);
            let columns = _mm512_add_epi32(_mm512_set1_epi32(start as i32), lane_index);
            // SAFETY: the stores write 16 entries from `len`, inside the
            // capacity reserved just above; `set_len` covers only the
            // `count_ones` entries that are differences (the rest of the
            // vector is spare capacity, overwritten later).
            unsafe {
                let values = _mm512_maskz_compress_ps(differ, _mm512_sub_ps(x, d));
                let columns = _mm512_maskz_compress_epi32(differ, columns);
                _mm512_storeu_ps(out.value.as_mut_ptr().add(len), values);
                _mm512_storeu_epi32(out.index.as_mut_ptr().add(len).cast(), columns);
                let written = differ.count_ones() as usize;
                out.index.set_len(len + written);
                out.value.set_len(len + written);
            }
        }
        start += 16;
    }
}

/// For each 8-bit mask, the lanes it selects in order, a byte each from
/// the lowest (the rest 0): AVX2's stand-in for a compress.
#[cfg(target_arch = "x86_64")]
static LEFT_PACK: [u64; 256] = {
    let mut table = [0u64; 256];
    let mut mask = 0;
    while mask < 256 {
        let (mut lane, mut slot, mut packed) = (0, 0, 0u64);
        while lane < 8 {
            if mask & (1 << lane) != 0 {
                packed |= (lane as u64) << (8 * slot);
                slot += 1;
            }
            lane += 1;
        }
        table[mask] = packed;
        mask += 1;
    }
    table
};

/// [`push_differences`] by one vector compare per 8 entries; the
/// differences and their columns are packed to the front of the vector by
/// a permutation from [`LEFT_PACK`] (its bytes widened to lanes: the
/// permutation is also the packed lanes' offsets) and stored whole into
/// space reserved once for the row; a block without any is skipped (most
/// are: timed inside training, the read took ~20 % less so). POPCNT counts
/// them (without it the compiler counted bits by multiplications).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
fn push_differences_avx2(row: &[f32], defaults: &[f32], out: &mut Entries) {
    use std::arch::x86_64::{
        __m256, _CMP_NEQ_UQ, _mm_loadl_epi64, _mm256_add_epi32, _mm256_cmp_ps,
        _mm256_cvtepu8_epi32, _mm256_movemask_ps, _mm256_permutevar8x32_ps, _mm256_set1_epi32,
        _mm256_storeu_ps, _mm256_storeu_si256, _mm256_sub_ps,
    };

    use super::simd::Lanes;
    let n = row.len().min(defaults.len());
    // Room for every entry of the row and a whole vector past the last.
    out.index.reserve(n + 8);
    out.value.reserve(n + 8);
    let mut len = out.len();
    let mut push = |start: usize, x: __m256, d: __m256| {
        let differ = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_NEQ_UQ>(x, d)) as usize;
        if differ == 0 {
            return;
        }
        // SAFETY: `differ` is below 256, an entry of the table, 8 bytes.
        let order =
            _mm256_cvtepu8_epi32(unsafe { _mm_loadl_epi64(LEFT_PACK.as_ptr().add(differ).cast()) });
        let values = _mm256_permutevar8x32_ps(_mm256_sub_ps(x, d), order);
        let columns = _mm256_add_epi32(_mm256_set1_epi32(start as i32), order);
        // SAFETY: the stores write 8 entries from `len`, and len + 8 is
        // at most the length before the row plus (entries so far, at most
        // `start`) plus 8 <= n + 8, inside the capacity reserved above.
        unsafe {
            _mm256_storeu_ps(out.value.as_mut_ptr().add(len), values);
            _mm256_storeu_si256(out.index.as_mut_ptr().add(len).cast(), columns);
        }
        len += differ.count_ones() as usize;
    };
    let whole = n / 8 * 8;
    for start in (0..whole).step_by(8) {
        // SAFETY: entries start..start + 8 <= n of both slices.
        let (x, d) = unsafe {
            (__m256::load(row.as_ptr().add(start)), __m256::load(defaults.as_ptr().add(start)))
        };
        push(start, x, d);
    }
    if whole < n {
        // SAFETY: the masked loads read only the n - whole entries below n;
        // the other lanes are 0 in both and so not different.
        let (x, d) = unsafe {
            let live = __m256::mask(n - whole);
            let x = __m256::load_masked(row.as_ptr().add(whole), live);
            (x, __m256::load_masked(defaults.as_ptr().add(whole), live))
        };
        push(whole, x, d);
    }
    // SAFETY: the entries below `len` were written above (a vector's
    // differences packed at its front), inside the capacity.
    unsafe {
        out.index.set_len(len);
        out.value.set_len(len);
    }
}

/// Many sums of weighted matrix rows, each an output row:
/// `out_r = base + sum over the entries (i, a) of r of a * matrix row i`, in
/// order (without the base: from +0). Matrix row i is
/// `matrix[i * stride..][..width]`, output row r `out[r * out_stride..][..width]`.
struct Sums<'a> {
    /// Output r's entries are `index, value [starts[r]..starts[r + 1]]`.
    index: &'a [u32],
    value: &'a [f32],
    starts: &'a [usize],
    matrix: &'a [f32],
    stride: usize,
    /// Added first: to every output, or (with `takes_base`) to output r
    /// when `takes_base[r] == 1` (a column whose default is 1).
    base: Option<&'a [f32]>,
    takes_base: Option<&'a [f32]>,
    out: &'a mut [f32],
    out_stride: usize,
    width: usize,
}

impl Sums<'_> {
    fn outputs(&self) -> usize {
        self.starts.len().saturating_sub(1)
    }

    /// Output r as one [`Sum`]; `None` past the last.
    #[inline(always)]
    fn sum(&mut self, r: usize) -> Option<Sum<'_>> {
        let (from, to) = (*self.starts.get(r)?, *self.starts.get(r + 1)?);
        let base = match self.takes_base {
            Some(takes) if takes.get(r) != Some(&1.0) => None,
            _ => self.base,
        };
        let at = r * self.out_stride;
        Some(Sum {
            index: self.index.get(from..to)?,
            value: self.value.get(from..to)?,
            matrix: self.matrix,
            stride: self.stride,
            base,
            out: self.out.get_mut(at..at + self.width)?,
        })
    }
}

/// Every output of `sums` (see [`Sums`]). The same operations in the same
/// order on every path, so the same bits; one call for all the outputs of
/// a batch, as a call for each (a few dozen cycles of checks and dispatch)
/// cost as much as a grid row's sum.
fn weighted_sums(sums: Sums<'_>) {
    let (width, outputs) = (sums.width, sums.outputs());
    assert!(sums.index.len() == sums.value.len(), "sparse sum: columns differ in length");
    assert!(sums.base.is_none_or(|b| b.len() == width), "sparse sum: base is not one row");
    assert!(sums.takes_base.is_none_or(|t| t.len() >= outputs), "sparse sum: too few flags");
    assert!(
        sums.starts.windows(2).all(|w| w[0] <= w[1])
            && sums.starts.last().is_none_or(|&s| s <= sums.index.len()),
        "sparse sum: entries out of order"
    );
    assert!(width <= sums.stride || sums.index.is_empty(), "sparse rows overlap");
    assert!(width <= sums.out_stride || outputs <= 1, "sparse sum: output rows overlap");
    assert!(
        outputs == 0 || (outputs - 1) * sums.out_stride + width <= sums.out.len(),
        "sparse sum: output too short"
    );
    let fits = |i: u32| (i as usize) * sums.stride + width <= sums.matrix.len();
    assert!(sums.index.iter().all(|&i| fits(i)), "sparse entry outside the matrix");
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F; every row an index names lies
            // inside `matrix` (checked above) and `base` has `width` entries.
            return unsafe { kernels::avx512(sums) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2; as above.
            return unsafe { kernels::avx2(sums) };
        }
    }
    weighted_sums_portable(sums)
}

/// One output of [`Sums`]: its entries, the matrix, its base and its row.
struct Sum<'a> {
    index: &'a [u32],
    value: &'a [f32],
    matrix: &'a [f32],
    stride: usize,
    base: Option<&'a [f32]>,
    out: &'a mut [f32],
}

#[inline(always)]
fn weighted_sums_portable(mut sums: Sums<'_>) {
    for r in 0..sums.outputs() {
        let Some(Sum { index, value, matrix, stride, base, out }) = sums.sum(r) else { return };
        let width = out.len();
        match base {
            Some(b) => out.copy_from_slice(b),
            None => out.fill(0.0),
        }
        for (&i, &a) in index.iter().zip(value) {
            let row = &matrix[i as usize * stride..i as usize * stride + width];
            out.iter_mut().zip(row).for_each(|(s, v)| *s += a * v);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod kernels {
    //! [`super::weighted_sums`] with a block of an output's columns held in
    //! registers, written once over a vector type ([`Lanes`]).
    use std::arch::x86_64::{__m256, __m512};

    use super::super::simd::Lanes;
    use super::{Sum, Sums};

    /// Eight vectors of 16 columns (128) at a time.
    ///
    /// # Safety
    /// The CPU has AVX-512F; every row an index names (`out.len()` entries
    /// from `i * stride`) lies inside `matrix`, and `base`, if given, has
    /// `out`'s length.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512(sums: Sums<'_>) {
        // SAFETY: the caller's guarantee.
        unsafe { outputs::<__m512>(sums) }
    }

    /// Eight vectors of 8 columns (64) at a time, half of AVX2's sixteen
    /// registers.
    ///
    /// # Safety
    /// As [`avx512`], the CPU having AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn avx2(sums: Sums<'_>) {
        // SAFETY: the caller's guarantee.
        unsafe { outputs::<__m256>(sums) }
    }

    /// Each output in turn.
    ///
    /// # Safety
    /// As [`avx512`] for `L`'s instruction set.
    #[inline(always)]
    unsafe fn outputs<L: Lanes>(mut sums: Sums<'_>) {
        for r in 0..sums.outputs() {
            let Some(sum) = sums.sum(r) else { return };
            // SAFETY: the caller's guarantee, for this output's row.
            unsafe { blocks::<L>(sum) }
        }
    }

    /// The columns in blocks of up to eight vectors.
    ///
    /// # Safety
    /// As [`avx512`] for `L`'s instruction set.
    #[inline(always)]
    unsafe fn blocks<L: Lanes>(mut sum: Sum<'_>) {
        let width = sum.out.len();
        let mut start = 0;
        while start < width {
            let n = (width - start).min(8 * L::N);
            // SAFETY: columns start..start + n of every row touched lie
            // inside `matrix`, `base` and `out` (the caller's guarantee).
            unsafe {
                match n.div_ceil(L::N) {
                    8 => block::<L, 8>(&mut sum, start, n),
                    7 => block::<L, 7>(&mut sum, start, n),
                    6 => block::<L, 6>(&mut sum, start, n),
                    5 => block::<L, 5>(&mut sum, start, n),
                    4 => block::<L, 4>(&mut sum, start, n),
                    3 => block::<L, 3>(&mut sum, start, n),
                    2 => block::<L, 2>(&mut sum, start, n),
                    _ => block::<L, 1>(&mut sum, start, n),
                }
            }
            start += n;
        }
    }

    /// Columns `start..start + n` in `V` vectors, the last one masked when
    /// it is partial.
    ///
    /// # Safety
    /// As [`blocks`], and `n` lies in `N (V - 1) + 1 ..= N V`.
    #[inline(always)]
    unsafe fn block<L: Lanes, const V: usize>(sum: &mut Sum<'_>, start: usize, n: usize) {
        // SAFETY: the caller's guarantee.
        unsafe {
            if n == L::N * V {
                block_of::<L, V, false>(sum, start, n)
            } else {
                block_of::<L, V, true>(sum, start, n)
            }
        }
    }

    /// [`block`], its last vector masked if `PARTIAL` (a mask held in a
    /// register is one accumulator fewer in AVX2's sixteen). Each entry
    /// adds `a * row`, which for `a = 1` is the row itself, bit for bit:
    /// one multiply and one add a vector, on separate ports, and no branch
    /// on the value, which let the compiler hoist the loads of both ways
    /// above it and spill an accumulator.
    ///
    /// # Safety
    /// As [`block`].
    #[inline(always)]
    unsafe fn block_of<L: Lanes, const V: usize, const PARTIAL: bool>(
        sum: &mut Sum<'_>,
        start: usize,
        n: usize,
    ) {
        let tail = n - L::N * (V - 1);
        // SAFETY: every load and store is of columns below start + n of a
        // row inside its slice (the caller's guarantee), the last vector's
        // masked to them when partial.
        unsafe {
            let mask = L::mask(tail);
            let load = |from: *const f32, v: usize| {
                if PARTIAL && v + 1 == V {
                    L::load_masked(from.add(L::N * v), mask)
                } else {
                    L::load(from.add(L::N * v))
                }
            };
            let mut acc = [L::zero(); V];
            if let Some(b) = sum.base {
                for (v, slot) in acc.iter_mut().enumerate() {
                    *slot = load(b.as_ptr().add(start), v);
                }
            }
            for (&i, &a) in sum.index.iter().zip(sum.value) {
                let row = sum.matrix.as_ptr().add(i as usize * sum.stride + start);
                let a = L::splat(a);
                for (v, slot) in acc.iter_mut().enumerate() {
                    *slot = L::add(*slot, L::mul(a, load(row, v)));
                }
            }
            for (v, &slot) in acc.iter().enumerate() {
                let to = sum.out.as_mut_ptr().add(start + L::N * v);
                if PARTIAL && v + 1 == V {
                    slot.store_first(to, tail, mask);
                } else {
                    slot.store(to);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_way_of_finding_the_differences_agrees() {
        // Lengths around the vector widths, with zeros, ones, other values
        // and a NaN (which differs from every default).
        let mut state = 7u64;
        let mut next = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 33) as usize
        };
        for n in [1, 3, 15, 16, 17, 63, 64, 65, 259, 900] {
            let row: Vec<f32> = (0..n)
                .map(|_| match next() % 7 {
                    0 => 1.0,
                    1 => 0.25,
                    2 if n > 100 => f32::NAN,
                    _ => 0.0,
                })
                .collect();
            let defaults: Vec<f32> = (0..n).map(|_| (next() % 2) as f32).collect();
            let mut by_hand = Vec::new();
            for k in 0..n {
                if row[k] != defaults[k] {
                    by_hand.push((k, row[k] - defaults[k]));
                }
            }
            // Appended after what is there already.
            by_hand.insert(0, (7, 0.5));
            let want: Vec<_> = by_hand.iter().map(|&(k, x)| (k, x.to_bits())).collect();
            let bits = |e: &Entries| {
                let pairs = e.index.iter().zip(&e.value);
                pairs.map(|(&k, x)| (k as usize, x.to_bits())).collect::<Vec<_>>()
            };
            let mut ways: Vec<(&str, PushDifferences)> =
                vec![("portable", push_differences_portable), ("dispatched", push_differences)];
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F.
                    ways.push(("avx512", |r, d, o| unsafe { push_differences_avx512(r, d, o) }));
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("popcnt")
                {
                    // SAFETY: the CPU has AVX2 and POPCNT.
                    ways.push(("avx2", |r, d, o| unsafe { push_differences_avx2(r, d, o) }));
                }
            }
            for (name, way) in ways {
                let mut got = Entries::default();
                got.push(7, 0.5);
                way(&row, &defaults, &mut got);
                assert_eq!(bits(&got), want, "{name}: n = {n}");
            }
        }
    }

    type PushDifferences = fn(&[f32], &[f32], &mut Entries);
    type SumKernel = fn(Sums<'_>);

    /// The portable row sums and each vector one this CPU runs.
    fn sum_kernels_of_this_cpu() -> Vec<(&'static str, SumKernel)> {
        let mut found: Vec<(&'static str, SumKernel)> =
            vec![("portable", weighted_sums_portable), ("dispatched", weighted_sums)];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F; the test's rows are in bounds.
                found.push(("avx512", |sums| unsafe { kernels::avx512(sums) }));
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2; as above.
                found.push(("avx2", |sums| unsafe { kernels::avx2(sums) }));
            }
        }
        found
    }

    #[test]
    fn every_way_of_summing_rows_agrees() {
        // Four outputs: two entries, none, four (a row twice, ones and
        // others), one; with no base, a base for all, and a base for the
        // outputs flagged 1; rows of the output longer than the sums.
        let index = [3u32, 0, 8, 3, 1, 7, 2];
        let value = [1.0f32, -0.5, 1.0, 0.25, 1.0, 3.0, -1.0];
        let starts = [0usize, 2, 2, 6, 7];
        let flags = [1.0f32, 0.0, 1.0, 0.0];
        for width in [1, 5, 16, 17, 64, 128, 130, 300] {
            let rows = 9;
            let matrix: Vec<f32> = (0..rows * width).map(|i| (i as f32 * 0.37).sin()).collect();
            let base: Vec<f32> = (0..width).map(|j| j as f32 * 0.01).collect();
            let out_stride = width + 3;
            for (b, takes) in
                [(None, None), (Some(&base[..]), None), (Some(&base[..]), Some(&flags))]
            {
                let mut by_hand = vec![f32::NAN; 4 * out_stride];
                for r in 0..4 {
                    let out = &mut by_hand[r * out_stride..r * out_stride + width];
                    match b {
                        Some(b) if takes.is_none_or(|t: &[f32; 4]| t[r] == 1.0) => {
                            out.copy_from_slice(b)
                        }
                        _ => out.fill(0.0),
                    }
                    for e in starts[r]..starts[r + 1] {
                        let (i, a) = (index[e] as usize, value[e]);
                        for j in 0..width {
                            let v = matrix[i * width + j];
                            out[j] += if a == 1.0 { v } else { a * v };
                        }
                    }
                }
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                for (name, kernel) in sum_kernels_of_this_cpu() {
                    let mut got = vec![f32::NAN; 4 * out_stride];
                    kernel(Sums {
                        index: &index,
                        value: &value,
                        starts: &starts,
                        matrix: &matrix,
                        stride: width,
                        base: b,
                        takes_base: takes.map(|t| &t[..]),
                        out: &mut got,
                        out_stride,
                        width,
                    });
                    // The gaps between output rows are left as they were.
                    assert_eq!(bits(&got), bits(&by_hand), "{name}: width {width}");
                }
            }
        }
    }

    /// Every field that the forward and the gradient read, values as bits.
    fn fields(b: &SparseBatch) -> String {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        format!(
            "{} {} {:?} {:?} {:?} {:?} {:?} {:?}",
            b.d,
            b.rows,
            b.entries.index,
            bits(&b.entries.value),
            bits(&b.defaults),
            b.ones.index,
            b.row_starts,
            b.counts
        )
    }

    #[test]
    fn a_batch_read_from_its_parts_is_the_batch_read_whole() {
        // Five parts of 4 rows of 40 columns. Columns 0..10 are ones in
        // every row (default 1 in each part and in the whole); columns
        // 10..13 are ones in parts 0 and 1 only (default 1 there, 0 in the
        // whole: those parts are scanned again); the rest a few scattered
        // values, a 0.5 among them.
        let (d, rows_per_part, parts_n) = (40, 4, 5);
        let mut x = vec![0.0f32; parts_n * rows_per_part * d];
        for (r, row) in x.chunks_exact_mut(d).enumerate() {
            row[..10].fill(1.0);
            if r < 2 * rows_per_part {
                row[10..13].fill(1.0);
            }
            if r == 1 {
                row[11] = 0.5; // not 0 or 1, on a column whose default flips
            }
            row[13 + (r * 7) % 27] = 1.0;
            row[13 + (r * 11) % 27] = 0.5;
        }
        let mut parts = vec![SparseBatch::default(); parts_n];
        for (part, rows) in parts.iter_mut().zip(x.chunks_exact(rows_per_part * d)) {
            part.read(rows, d);
        }
        assert_eq!(parts[0].defaults[10], 1.0, "the test needs parts with other defaults");
        let mut whole = SparseBatch::default();
        whole.read(&x, d);
        assert_eq!(whole.defaults[10], 0.0);
        let mut from_parts = SparseBatch::default();
        from_parts.read_parts(&parts, &x, d);
        assert_eq!(fields(&from_parts), fields(&whole));
        // Parts that do not add up to the batch: read whole.
        from_parts.read_parts(&parts[1..], &x, d);
        assert_eq!(fields(&from_parts), fields(&whole));
    }

    #[test]
    fn parts_with_other_defaults_patched_or_scanned_give_the_batch_read_whole() {
        // Parts of 3 rows of 37 columns (not a whole number of vectors):
        // each column is 1 with its own chance, so a part's majority often
        // differs from the batch's, in a few columns (patched) or many
        // (scanned again); now and then an entry is 0.5, NaN or -0.
        let (d, rows_per_part, parts_n) = (37, 3, 5);
        let (mut patched, mut scanned) = (0, 0);
        let mut state = 7u64;
        let mut uniform = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        for trial in 0..200 {
            let chances: Vec<f32> = (0..d)
                .map(|k| match (trial + k) % 4 {
                    0 => 0.05,
                    1 => 0.95,
                    _ => uniform(),
                })
                .collect();
            let x: Vec<f32> = (0..parts_n * rows_per_part * d)
                .map(|i| {
                    let (u, odd) = (uniform(), uniform());
                    match odd {
                        o if o < 0.02 => 0.5,
                        o if o < 0.03 => f32::NAN,
                        o if o < 0.04 => -0.0,
                        _ => f32::from(u8::from(u < chances[i % d])),
                    }
                })
                .collect();
            let mut parts = vec![SparseBatch::default(); parts_n];
            for (part, rows) in parts.iter_mut().zip(x.chunks_exact(rows_per_part * d)) {
                part.read(rows, d);
            }
            let mut whole = SparseBatch::default();
            whole.read(&x, d);
            for part in &parts {
                let changed = (0..d).filter(|&k| part.defaults[k] != whole.defaults[k]).count();
                match changed {
                    0 => {}
                    n if n * RESCAN_BEYOND > d => scanned += 1,
                    _ => patched += 1,
                }
            }
            let mut from_parts = SparseBatch::default();
            from_parts.read_parts(&parts, &x, d);
            assert_eq!(fields(&from_parts), fields(&whole), "trial {trial}");
        }
        assert!(patched > 50 && scanned > 50, "both ways need trying: {patched}, {scanned}");
    }

    #[test]
    fn a_patched_row_is_the_row_read_against_the_new_defaults() {
        // Old defaults 1 at columns 0, 2 and 4 (of 6), new ones 0 at 0 and
        // 4: the row [1, 0, 1, 0.5, 0, 1] had (3, 0.5), (4, -1), (5, 1); now
        // column 0 enters (1 - 0), column 4 leaves (0 is its new default)
        // and the rest stay as they were.
        let row = [1.0, 0.0, 1.0, 0.5, 0.0, 1.0];
        let old_defaults = [1.0, 0.0, 1.0, 0.0, 1.0, 0.0];
        let new_defaults = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        let mut old = Entries::default();
        push_differences(&row, &old_defaults, &mut old);
        assert_eq!((&old.index[..], &old.value[..]), (&[3, 4, 5][..], &[0.5, -1.0, 1.0][..]));
        let mut out = Entries::default();
        out.push(9, 9.0); // entries before the row stay
        patch_row(&row, &old.index, &old.value, &[0, 4], &new_defaults, &mut out);
        assert_eq!(out.index, [9, 0, 3, 5]);
        assert_eq!(out.value, [9.0, 1.0, 0.5, 1.0]);
        let mut read = Entries::default();
        read.push(9, 9.0);
        push_differences(&row, &new_defaults, &mut read);
        assert_eq!((read.index, read.value), (out.index, out.value));
    }
}
