//! `advance` + `measure` (and `set_rates`) allocate nothing after construction.
//! A counting global allocator of its own, hence a test file of its own.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use plant_model::{DgMeasurement, Plant, PlantParams};

struct Counting;

static BYTES: AtomicU64 = AtomicU64::new(0);
static CALLS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        BYTES.fetch_add(layout.size() as u64, Ordering::SeqCst);
        CALLS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        BYTES.fetch_add(new_size as u64, Ordering::SeqCst);
        CALLS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn advance_and_measure_allocate_nothing() {
    let mut plant = Plant::new(&PlantParams::paper_4dg()).unwrap();
    let mut m = [DgMeasurement::default(); 4];
    let u_f = [0.5, -0.5, 0.0, 0.0];
    let u_v = [0.0, 1.0, -1.0, 0.0];
    let n = plant.steps_per(1e-3).unwrap();
    assert_eq!(n, 20);
    // Warm-up (nothing lazy should exist, but be fair).
    plant.advance(1e-3).unwrap();
    let (b0, c0) = (BYTES.load(Ordering::SeqCst), CALLS.load(Ordering::SeqCst));
    for k in 0..1000 {
        if k % 100 == 0 {
            plant.set_rates(&u_f, &u_v);
        }
        plant.advance(1e-3).unwrap();
        plant.measure(&mut m);
    }
    // Error paths must not allocate either (bounded, Copy-like errors).
    plant.set_rates(&[f64::NAN, 0.0, 0.0, 0.0], &u_v);
    assert!(plant.advance(1e-3).is_err());
    assert!(plant.advance(3e-5).is_err());
    let (b1, c1) = (BYTES.load(Ordering::SeqCst), CALLS.load(Ordering::SeqCst));
    assert_eq!(
        (b1 - b0, c1 - c0),
        (0, 0),
        "bytes and allocation calls during 1 s of advance+measure"
    );
    assert!(m[0].v_od > 300.0);
}
