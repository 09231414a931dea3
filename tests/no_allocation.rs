//! The detector's promise: buffers are allocated once per image size; detecting another frame of that
//! size allocates nothing. Checked with a counting global allocator (this test binary only).

#![allow(unsafe_code, reason = "a GlobalAlloc that counts allocations must implement the unsafe trait")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use millpose_core::aruco::{Detector, DetectorConfig};
use nalgebra::Point2;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call forwards to the system allocator unchanged; the counter has no effect on memory.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn detecting_a_second_frame_allocates_nothing() {
    let marker = |id: u32, x: f64, y: f64, s: f64| {
        let corners = [
            Point2::new(x, y),
            Point2::new(x + s, y + 3.0),
            Point2::new(x + s - 2.0, y + s),
            Point2::new(x - 1.0, y + s - 2.0),
        ];
        (id, common::marker_homography(corners))
    };
    let first = common::render_markers(
        320,
        240,
        &[marker(3, 30.0, 30.0, 60.0), marker(40, 180.0, 100.0, 45.0)],
        1.0,
        2,
    );
    let second = common::render_markers(
        320,
        240,
        &[marker(3, 40.0, 50.0, 58.0), marker(77, 170.0, 90.0, 50.0), marker(8, 100.0, 160.0, 40.0)],
        1.0,
        2,
    );
    let mut detector = Detector::new(DetectorConfig::default(), 320, 240);
    let mut out = Vec::with_capacity(64);
    // Warm-up frames: every buffer reaches its working size (both images, the larger needs first).
    for image in [&first, &second, &first, &second] {
        detector.detect(&image.view(), None, &mut out);
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    detector.detect(&first.view(), None, &mut out);
    let found_first = out.len();
    detector.detect(&second.view(), None, &mut out);
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!((found_first, out.len()), (2, 3));
    assert_eq!(allocations, 0, "detect allocated {allocations} times in steady state");
}
