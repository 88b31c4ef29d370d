//! A recycling pool for matrix storage, so that a tape cleared between training steps
//! reuses the buffers of the previous step instead of asking the allocator again.
//!
//! Large activations (a 6400 × 64 f32 matrix is 1.6 MB) sit above glibc's mmap threshold,
//! so without reuse every step would map and fault fresh pages for each of them.

use crate::{Mat, Real};
use std::collections::HashMap;

/// Buffers keyed by their length, each tagged with the generation (step) it was returned in.
#[derive(Debug, Default)]
pub(crate) struct Pool {
    free: HashMap<usize, Vec<(u64, Vec<Real>)>>,
    generation: u64,
}

impl Pool {
    /// A zero-filled `rows × cols` matrix, from a recycled buffer when one of that size is free.
    pub(crate) fn zeros(&mut self, rows: usize, cols: usize) -> Mat {
        let len = rows * cols;
        let data = match self.free.get_mut(&len).and_then(Vec::pop) {
            Some((_, mut v)) => {
                v.fill(0.0);
                v
            }
            None => vec![0.0; len],
        };
        Mat::from_shape_vec((rows, cols), data).expect("pool: length matches shape")
    }

    /// A `rows × cols` matrix whose contents are unspecified (a recycled buffer's old
    /// numbers, or zeros): for outputs that the caller overwrites entirely.
    pub(crate) fn take(&mut self, rows: usize, cols: usize) -> Mat {
        let len = rows * cols;
        let data = match self.free.get_mut(&len).and_then(Vec::pop) {
            Some((_, v)) => v,
            None => vec![0.0; len],
        };
        Mat::from_shape_vec((rows, cols), data).expect("pool: length matches shape")
    }

    /// A copy of `src` in a recycled buffer (standard layout).
    pub(crate) fn copy_of(&mut self, src: ndarray::ArrayView2<'_, Real>) -> Mat {
        let (r, c) = src.dim();
        let mut m = self.take(r, c);
        m.assign(&src);
        m
    }

    /// Returns a matrix's storage to the pool.
    pub(crate) fn give(&mut self, m: Mat) {
        let (v, _) = m.into_raw_vec_and_offset();
        if !v.is_empty() {
            self.free
                .entry(v.len())
                .or_default()
                .push((self.generation, v));
        }
    }

    /// Starts a new generation and drops buffers that sat unused through a whole step:
    /// memory stays bounded by what the last two steps needed.
    pub(crate) fn next_generation(&mut self) {
        let keep_from = self.generation;
        self.free.retain(|_, bucket| {
            bucket.retain(|(g, _)| *g >= keep_from);
            !bucket.is_empty()
        });
        self.generation += 1;
    }
}

#[cfg(test)]
impl Pool {
    /// Free buffers of length `len` (for tests).
    pub(crate) fn free_count(&self, len: usize) -> usize {
        self.free.get(&len).map_or(0, Vec::len)
    }
}
