//! After `Data::new`, no algorithm allocates: a counting global allocator sees
//! zero allocations across many calls of each, on every shipped arm, and a
//! runtime payload change.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use dynamics::{
    aba, compute_coriolis_matrix, compute_generalized_gravity, compute_joint_torque_regressor,
    compute_kinetic_energy, compute_potential_energy, crba, friction_torque, nonlinear_effects,
    payload_regressor, rnea, Data, Payload,
};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's contract is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn no_algorithm_allocates_after_data_new() {
    for arm in ["panda", "ur5", "xarm7", "paper", "xarm7_continuous"] {
        let fx = common::load_fixture(arm);
        let mut model = common::model_for(
            &fx.urdf,
            &fx.tip,
            &fx.armature,
            fx.payload.as_ref(),
            fx.gravity,
        );
        let mut data = Data::new(&model);
        let states: Vec<_> = fx.states.iter().take(50).cloned().collect();
        let mut fr = vec![0.0; model.nv()];
        let mut sink = 0.0;
        ALLOCS.store(0, Ordering::SeqCst);
        COUNTING.store(true, Ordering::SeqCst);
        for s in &states {
            sink += rnea(&model, &mut data, &s.q, &s.qd, &s.qdd).unwrap()[0];
            sink += crba(&model, &mut data, &s.q).unwrap()[(0, 0)];
            sink += aba(&model, &mut data, &s.q, &s.qd, &s.tau_in).unwrap()[0];
            sink += compute_generalized_gravity(&model, &mut data, &s.q).unwrap()[0];
            sink += nonlinear_effects(&model, &mut data, &s.q, &s.qd).unwrap()[0];
            sink += compute_coriolis_matrix(&model, &mut data, &s.q, &s.qd).unwrap()[(0, 0)];
            sink += compute_joint_torque_regressor(&model, &mut data, &s.q, &s.qd, &s.qdd).unwrap()
                [(0, 0)];
            sink += payload_regressor(&model, &mut data, &s.q, &s.qd, &s.qdd).unwrap()[(0, 0)];
            sink += compute_kinetic_energy(&model, &mut data, &s.q, &s.qd).unwrap();
            sink += compute_potential_energy(&model, &mut data, &s.q).unwrap();
            friction_torque(&model, &s.qd, &mut fr).unwrap();
            model
                .set_payload(Payload::point(
                    sink.abs().min(3.0),
                    nalgebra::Vector3::zeros(),
                ))
                .unwrap();
        }
        COUNTING.store(false, Ordering::SeqCst);
        let n = ALLOCS.load(Ordering::SeqCst);
        assert!(sink.is_finite());
        assert_eq!(
            n,
            0,
            "{arm}: {n} allocations in {} rounds of every algorithm",
            states.len()
        );
        // the counter counts: one Vec is seen
        COUNTING.store(true, Ordering::SeqCst);
        let v = std::hint::black_box(vec![1u8; 16]);
        COUNTING.store(false, Ordering::SeqCst);
        drop(v);
        assert_eq!(
            ALLOCS.load(Ordering::SeqCst),
            1,
            "the counting allocator counts"
        );
    }
}
