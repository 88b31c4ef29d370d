//! A recycling pool for matrix storage, so that a tape cleared between training steps
//! reuses the buffers of the previous step instead of asking the allocator again.
//!
//! Large activations (a 6400 × 64 f32 matrix is 1.6 MB) sit above glibc's mmap threshold,
//! so without reuse every step would map and fault fresh pages for each of them.

use crate::{Mat, Real};
use std::collections::BTreeMap;

/// A request for `len` values may take a free buffer whose capacity is up to this many
/// times `len`: episodes of different lengths make every step's matrices a little larger
/// or smaller than the last step's, and exact-size reuse would then allocate (and fault
/// in) a whole new step's storage while holding the old one.
const MAX_SLACK: usize = 2;

/// Free buffers keyed by their capacity, each tagged with the generation (step) it was
/// returned in.
#[derive(Debug, Default)]
pub(crate) struct Pool {
    free: BTreeMap<usize, Vec<(u64, Vec<Real>)>>,
    generation: u64,
}

impl Pool {
    /// The free buffer of the smallest capacity in `len ..= MAX_SLACK·len`, if any.
    fn pop_fit(&mut self, len: usize) -> Option<Vec<Real>> {
        if len == 0 {
            return None;
        }
        let cap = *self
            .free
            .range(len..=len.saturating_mul(MAX_SLACK))
            .next()?
            .0;
        let bucket = self.free.get_mut(&cap)?;
        let (_, v) = bucket.pop()?;
        if bucket.is_empty() {
            self.free.remove(&cap);
        }
        Some(v)
    }

    /// A zero-filled `rows × cols` matrix, from a recycled buffer when one fits.
    pub(crate) fn zeros(&mut self, rows: usize, cols: usize) -> Mat {
        let len = rows * cols;
        let data = match self.pop_fit(len) {
            Some(mut v) => {
                v.clear();
                v.resize(len, 0.0);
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
        let data = match self.pop_fit(len) {
            Some(mut v) => {
                // Within the capacity: no reallocation; only a grown tail is written.
                if v.len() >= len {
                    v.truncate(len);
                } else {
                    v.resize(len, 0.0);
                }
                v
            }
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
        if v.capacity() > 0 {
            self.free
                .entry(v.capacity())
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
    /// Free buffers of capacity `len` (for tests).
    pub(crate) fn free_count(&self, len: usize) -> usize {
        self.free.get(&len).map_or(0, Vec::len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn buffer_of(m: &Mat) -> *const Real {
        m.as_ptr()
    }

    #[test]
    fn a_slightly_smaller_or_larger_request_reuses_a_free_buffer() {
        let mut pool = Pool::default();
        let big = pool.take(100, 10);
        let at = buffer_of(&big);
        pool.give(big);
        // Shorter episodes: 700 of the 1000 values, the same allocation.
        let short = pool.take(70, 10);
        assert_eq!((buffer_of(&short), short.dim()), (at, (70, 10)));
        pool.give(short);
        // Back to a longer batch: the capacity still holds it, and zeros are zeros.
        let z = pool.zeros(90, 10);
        assert_eq!(buffer_of(&z), at);
        assert!(z.iter().all(|&v| v == 0.0));
        pool.give(z);
        assert_eq!(pool.free_count(1000), 1, "given back under its capacity");
    }

    #[test]
    fn a_request_for_less_than_half_a_buffer_allocates_anew() {
        let mut pool = Pool::default();
        pool.give(Mat::zeros((100, 10)));
        let small = pool.take(49, 10);
        assert_eq!(small.dim(), (49, 10));
        assert_eq!(
            pool.free_count(1000),
            1,
            "the large buffer is not spent on it"
        );
        let larger = pool.take(101, 10);
        assert_eq!(larger.dim(), (101, 10));
        assert_eq!(pool.free_count(1000), 1, "too small for 1010 values");
    }

    #[test]
    fn the_smallest_buffer_that_fits_is_taken() {
        let mut pool = Pool::default();
        pool.give(Mat::zeros((1, 1900)));
        pool.give(Mat::zeros((1, 1200)));
        let m = pool.take(1, 1000);
        assert_eq!(m.len(), 1000);
        assert_eq!((pool.free_count(1200), pool.free_count(1900)), (0, 1));
    }
}
