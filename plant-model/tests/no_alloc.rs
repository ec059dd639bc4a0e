//! `advance` + `measure` (and `set_rates`) allocate nothing after construction.
//! A counting global allocator (the kit's, read for the whole process), hence a test file of
//! its own.

use plant_model::{DgMeasurement, Plant, PlantParams};
use resync_tests::alloc::{all_threads, assert_installed, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// One test for both shipped plants: the counter is the whole process's, so the two must not
/// run at once.
#[test]
fn advance_and_measure_allocate_nothing() {
    assert_installed();
    allocate_nothing(PlantParams::paper_4dg());
    allocate_nothing(PlantParams::ieee34());
}

fn allocate_nothing(p: PlantParams) {
    let mut plant = Plant::new(&p).unwrap();
    let mut m = [DgMeasurement::default(); 4];
    let u_f = [0.5, -0.5, 0.0, 0.0];
    let u_v = [0.0, 1.0, -1.0, 0.0];
    let n = plant.steps_per(1e-3).unwrap();
    assert_eq!(n, 20);
    // Warm-up (nothing lazy should exist, but be fair).
    plant.advance(1e-3).unwrap();
    let before = all_threads();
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
    let d = all_threads() - before;
    assert_eq!(
        (d.bytes, d.calls),
        (0, 0),
        "bytes and allocation calls during 1 s of advance+measure"
    );
    assert!(m[0].v_od > 300.0);
}
