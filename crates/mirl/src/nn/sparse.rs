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

/// The entries of a batch that differ from their column's default.
#[derive(Debug, Clone, Default)]
pub struct SparseBatch {
    /// Input length d.
    d: usize,
    /// Rows in the batch.
    rows: usize,
    /// Each column's default: 0 or 1.
    defaults: Vec<f32>,
    /// The columns whose default is 1, ascending, each with a weight of 1
    /// (the forward's base sum takes them as they are).
    ones: Vec<(usize, f32)>,
    /// Row r's entries, `(column, x - default)`, at `row_starts[r]..row_starts[r + 1]`.
    entries: Vec<(usize, f32)>,
    row_starts: Vec<usize>,
    /// The same entries by column, `(row, x - default)`, at `column_starts[k]..`.
    by_column: Vec<(usize, f32)>,
    column_starts: Vec<usize>,
    /// Scratch: ones per column while reading, next slot per column while indexing.
    counts: Vec<u32>,
    next: Vec<usize>,
}

impl SparseBatch {
    /// Reads a `rows x d` batch, row-major.
    pub fn read(&mut self, x: &[f32], d: usize) {
        assert!(d > 0 && x.len().is_multiple_of(d), "sparse batch is not a whole number of rows");
        let rows = x.len() / d;
        self.d = d;
        self.rows = rows;
        let counts = &mut self.counts;
        counts.clear();
        counts.resize(d, 0);
        let (defaults, entries, row_starts) =
            (&mut self.defaults, &mut self.entries, &mut self.row_starts);
        with_vectors(|| {
            for row in x.chunks_exact(d) {
                for (count, &v) in counts.iter_mut().zip(row) {
                    *count += u32::from(v == 1.0);
                }
            }
            defaults.clear();
            defaults.extend(counts.iter().map(|&n| if 2 * n as usize > rows { 1.0 } else { 0.0 }));
            entries.clear();
            row_starts.clear();
            row_starts.push(0);
            for row in x.chunks_exact(d) {
                push_differences(row, defaults, entries);
                row_starts.push(entries.len());
            }
        });
        self.ones.clear();
        self.ones.extend((0..d).filter(|&k| self.defaults[k] == 1.0).map(|k| (k, 1.0)));
    }

    /// `out = x * w`, `w` being `d x width` row-major and `out` `rows x width`.
    pub fn forward(&self, w: &[f32], out: &mut [f32]) {
        let (d, rows) = (self.d, self.rows);
        assert!(d > 0 && w.len().is_multiple_of(d), "sparse forward: weight is not d x width");
        let width = w.len() / d;
        assert_eq!(out.len(), rows * width, "sparse forward: output is not rows x width");
        with_vectors(|| {
            let mut base = vec![0.0; width];
            weighted_sum(&self.ones, |k| &w[k * width..(k + 1) * width], &[], &mut base);
            for (r, o) in out.chunks_exact_mut(width).enumerate() {
                let picks = &self.entries[self.row_starts[r]..self.row_starts[r + 1]];
                weighted_sum(picks, |k| &w[k * width..(k + 1) * width], &base, o);
            }
        });
    }

    /// `g = x^T * delta`, with `delta` `rows x width` and `delta_sum` its
    /// column sums (the bias gradient, computed by the caller).
    pub fn weight_gradient(&mut self, delta: &[f32], delta_sum: &[f32], g: &mut [f32]) {
        let (d, rows, width) = (self.d, self.rows, delta_sum.len());
        assert_eq!(delta.len(), rows * width, "sparse gradient: delta is not rows x width");
        assert_eq!(g.len(), d * width, "sparse gradient: gradient is not d x width");
        self.index_by_column();
        let zero = vec![0.0; width];
        with_vectors(|| {
            for (k, gk) in g.chunks_exact_mut(width).enumerate() {
                let picks = &self.by_column[self.column_starts[k]..self.column_starts[k + 1]];
                let base = if self.defaults[k] == 1.0 { delta_sum } else { &zero };
                weighted_sum(picks, |r| &delta[r * width..(r + 1) * width], base, gk);
            }
        });
    }

    /// Sorts the entries by column (rows ascending within one), by counting.
    fn index_by_column(&mut self) {
        let d = self.d;
        self.column_starts.clear();
        self.column_starts.resize(d + 1, 0);
        for &(k, _) in &self.entries {
            self.column_starts[k + 1] += 1;
        }
        for k in 0..d {
            self.column_starts[k + 1] += self.column_starts[k];
        }
        let next = &mut self.next;
        next.clear();
        next.extend_from_slice(&self.column_starts[..d]);
        self.by_column.clear();
        self.by_column.resize(self.entries.len(), (0, 0.0));
        for r in 0..self.rows {
            for &(k, v) in &self.entries[self.row_starts[r]..self.row_starts[r + 1]] {
                self.by_column[next[k]] = (r, v);
                next[k] += 1;
            }
        }
    }
}

/// Appends `(k, row[k] - defaults[k])` for every k where they differ
/// (`!=`, so a NaN counts as different), k ascending.
#[inline(always)]
fn push_differences(row: &[f32], defaults: &[f32], out: &mut Vec<(usize, f32)>) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F, checked just above.
        return unsafe { push_differences_avx512(row, defaults, out) };
    }
    push_differences_portable(row, defaults, out)
}

/// [`push_differences`] branch-free over blocks of 64, so that a random mix
/// costs no mispredictions.
#[inline(always)]
fn push_differences_portable(row: &[f32], defaults: &[f32], out: &mut Vec<(usize, f32)>) {
    for (block, (xs, ds)) in row.chunks(64).zip(defaults.chunks(64)).enumerate() {
        let mut mask = 0u64;
        for (j, (x, d)) in xs.iter().zip(ds).enumerate() {
            mask |= u64::from(x != d) << j;
        }
        while mask != 0 {
            let j = mask.trailing_zeros() as usize;
            out.push((block * 64 + j, xs[j] - ds[j]));
            mask &= mask - 1;
        }
    }
}

/// [`push_differences`] by one vector compare per 16 entries.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn push_differences_avx512(row: &[f32], defaults: &[f32], out: &mut Vec<(usize, f32)>) {
    use std::arch::x86_64::{_CMP_NEQ_UQ, _mm512_mask_cmp_ps_mask, _mm512_maskz_loadu_ps};
    let n = row.len().min(defaults.len());
    let mut start = 0;
    while start < n {
        let lanes = (n - start).min(16);
        let live: u16 = if lanes == 16 { u16::MAX } else { (1u16 << lanes) - 1 };
        // SAFETY: the masked loads read only lanes below `lanes`, which lie
        // inside both slices (start + lanes <= n).
        let mut differ = unsafe {
            let x = _mm512_maskz_loadu_ps(live, row.as_ptr().add(start));
            let d = _mm512_maskz_loadu_ps(live, defaults.as_ptr().add(start));
            _mm512_mask_cmp_ps_mask::<_CMP_NEQ_UQ>(live, x, d)
        };
        while differ != 0 {
            let k = start + differ.trailing_zeros() as usize;
            out.push((k, row[k] - defaults[k]));
            differ &= differ - 1;
        }
        start += 16;
    }
}

/// `out = base + sum over (i, a) in picks of a * row(i)`, in order (`base`
/// empty: from zero). The sum is kept in a block of registers, 64 columns at
/// a time; a one (a one-hot input) adds the row as it is.
#[inline(always)]
fn weighted_sum<'a>(
    picks: &[(usize, f32)],
    row: impl Fn(usize) -> &'a [f32],
    base: &[f32],
    out: &mut [f32],
) {
    const BLOCK: usize = 64;
    let width = out.len();
    let mut start = 0;
    while start < width {
        let n = BLOCK.min(width - start);
        let mut acc = [0.0f32; BLOCK];
        if !base.is_empty() {
            acc[..n].copy_from_slice(&base[start..start + n]);
        }
        for &(i, a) in picks {
            let r = &row(i)[start..start + n];
            if n == BLOCK {
                let r: &[f32; BLOCK] = r.try_into().unwrap_or(&[0.0; BLOCK]);
                if a == 1.0 {
                    acc.iter_mut().zip(r).for_each(|(s, v)| *s += v);
                } else {
                    acc.iter_mut().zip(r).for_each(|(s, v)| *s += a * v);
                }
            } else {
                acc.iter_mut().zip(r).for_each(|(s, v)| *s += if a == 1.0 { *v } else { a * v });
            }
        }
        out[start..start + n].copy_from_slice(&acc[..n]);
        start += n;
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
            let (mut portable, mut dispatched) = (Vec::new(), Vec::new());
            push_differences_portable(&row, &defaults, &mut portable);
            push_differences(&row, &defaults, &mut dispatched);
            let bits =
                |v: &[(usize, f32)]| v.iter().map(|&(k, x)| (k, x.to_bits())).collect::<Vec<_>>();
            assert_eq!(bits(&portable), bits(&by_hand), "n = {n}");
            assert_eq!(bits(&dispatched), bits(&by_hand), "n = {n}");
        }
    }
}
