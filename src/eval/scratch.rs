//! Per-thread working buffers that outlive one image's scoring.
//!
//! Scoring an image gathers its valid pixels into two image-sized buffers.
//! Allocated afresh for every image, those are megabytes that the allocator
//! takes from the kernel and the kernel faults in and zeroes again, page by
//! page: with the medians' old 2^16-bucket histograms, a quarter of the p3depth
//! preset's time from Python (which has no mimalloc to keep them, unlike the
//! binary).
//! A buffer taken here is handed back to its thread's pool when dropped, so the
//! next image on that thread reuses the same pages. Taking one while another
//! is out (nested scoring, a rayon job stolen mid-image) just allocates.
use std::cell::RefCell;
use std::ops::{Deref, DerefMut};

/// How many buffers a thread keeps (one image needs two at a time), and the
/// largest kept: 2^24 f32 (64 MiB, a 4K image's); a larger one is freed rather
/// than held by an idle thread.
const KEPT: usize = 4;
const KEPT_LEN: usize = 1 << 24;

thread_local! {
    static POOL: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
}

/// An f32 buffer on loan from this thread's pool; `Deref`s to its `Vec`.
pub struct Pooled {
    buf: Vec<f32>,
}

/// A buffer of exactly `len` f32 whose contents are unspecified (what a
/// previous user left, or zeros): for callers that write before they read.
pub fn uninit(len: usize) -> Pooled {
    let mut buf = POOL.with(|p| p.borrow_mut().pop()).unwrap_or_default();
    if buf.len() < len {
        buf.resize(len, 0.0);
    } else {
        buf.truncate(len);
    }
    Pooled { buf }
}

impl Deref for Pooled {
    type Target = Vec<f32>;
    fn deref(&self) -> &Vec<f32> {
        &self.buf
    }
}

impl DerefMut for Pooled {
    fn deref_mut(&mut self) -> &mut Vec<f32> {
        &mut self.buf
    }
}

impl Drop for Pooled {
    fn drop(&mut self) {
        let buf = std::mem::take(&mut self.buf);
        // During thread teardown the pool may be gone: the buffer is then freed.
        let _ = POOL.try_with(|p| {
            if let Ok(mut pool) = p.try_borrow_mut() {
                if pool.len() < KEPT && buf.capacity() <= KEPT_LEN {
                    pool.push(buf);
                }
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_returned_buffer_is_reused_with_its_pages() {
        let first = uninit(1 << 20);
        let ptr = first.as_ptr();
        drop(first);
        let again = uninit(1000);
        assert_eq!(again.as_ptr(), ptr, "same allocation");
        assert_eq!(again.len(), 1000);
    }

    #[test]
    fn a_buffer_grows_to_the_length_asked() {
        drop(uninit(64));
        assert_eq!(uninit(128).len(), 128);
    }

    #[test]
    fn two_at_once_are_distinct() {
        let a = uninit(10);
        let b = uninit(10);
        assert_ne!(a.as_ptr(), b.as_ptr());
    }
}
