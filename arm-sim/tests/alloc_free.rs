//! After `Plant::new`, a step allocates nothing: a counting global allocator
//! sees zero allocations over 1000 periods of every shipped arm.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use arm_sim::{JointSines, Plant, RobotChoice, SineSpec};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_plant_step_allocates_nothing() {
    let robots = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../robots"));
    for name in arm_sim::robot::SHIPPED {
        let model = RobotChoice::parse(name, &robots).unwrap().model().unwrap();
        let n = model.nv();
        let traj = JointSines::within_limits(&model, &SineSpec::default());
        let q0 = traj.at(0.0).q;
        let mut plant = Plant::new(model, &q0[..n], &vec![0.0; n], 1e-3, 10).unwrap();
        let tau = [1.0; 12];
        let before = ALLOCS.load(Ordering::Relaxed);
        for k in 0..1000 {
            let sp = traj.at(f64::from(k) * 1e-3);
            std::hint::black_box(&sp);
            plant.step(&tau[..n]).unwrap();
        }
        let got = ALLOCS.load(Ordering::Relaxed) - before;
        assert_eq!(got, 0, "{name}: {got} allocations in 1000 steps");
    }
    let before = ALLOCS.load(Ordering::Relaxed);
    let v = std::hint::black_box(vec![1u8; 64]);
    assert!(
        ALLOCS.load(Ordering::Relaxed) > before,
        "the counting allocator counts"
    );
    drop(v);
}
