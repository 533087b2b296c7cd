//! `update()` of the neural laws must not allocate: a counting global allocator
//! (test binary only) counts this thread's allocations across many updates.
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;
thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static A: Counting = Counting;

#[test]
fn neural_law_updates_do_not_allocate() {
    use crate::closed_loop::control_input;
    use arm_model::Plant;
    use trajectory::{tick_time, TrajectorySpec};
    let c = crate::testutil::ctx();
    let traj = TrajectorySpec::paper().build().unwrap();
    // the counter works
    let b = ALLOCS.with(|a| a.get());
    std::hint::black_box(vec![1u8; 16]);
    assert!(ALLOCS.with(|a| a.get()) > b);
    for name in [
        "nn-feedforward",
        "nn-feedback",
        "nn-feedback-error",
        "nn-nonmodel",
    ] {
        let mut law = crate::build(name, &toml::Table::new(), &c).unwrap();
        let mut plant = Plant::new(
            c.true_model,
            Default::default(),
            Default::default(),
            c.dt,
            10,
        );
        let before = ALLOCS.with(|a| a.get());
        for k in 0..2000u64 {
            let sp = traj.sample(tick_time(k, c.dt));
            let i = control_input(k, c.dt, &plant.state, &sp);
            if k == 0 {
                law.activate(&i);
            }
            let tau = law.update(&i).unwrap();
            plant.step(&tau).unwrap();
        }
        let after = ALLOCS.with(|a| a.get());
        assert_eq!(
            after,
            before,
            "{name}: {} allocations in 2000 ticks",
            after - before
        );
    }
}

/// The laws for any arm do not allocate in `update()` either (Panda, 2000
/// ticks of the in-process loop, each law).
#[test]
fn any_arm_law_updates_do_not_allocate() {
    use crate::any_arm::{build, ArmContext, ArmInput, ARM_LAWS};
    use arm_sim::{JointSines, Plant, RobotChoice, SineSpec};
    let dir = std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../robots"));
    let model = RobotChoice::parse("panda", &dir).unwrap().model().unwrap();
    let ctx = ArmContext::new(model.clone(), 1e-3);
    let traj = JointSines::within_limits(&model, &SineSpec::default());
    for name in ARM_LAWS {
        let mut law = build(name, &toml::Table::new(), &ctx).unwrap();
        let sp0 = traj.at(0.0);
        let mut plant = Plant::new(model.clone(), &sp0.q[..7], &[0.0; 7], 1e-3, 10).unwrap();
        let mut tau = [0.0; 7];
        let before = ALLOCS.with(|a| a.get());
        for k in 0..2000u64 {
            let sp = traj.at(k as f64 * 1e-3);
            let st = *plant.state();
            let i = ArmInput {
                dof: 7,
                q: st.q,
                qd: st.qd,
                q_d: sp.q,
                qd_d: sp.qd,
                qdd_d: sp.qdd,
            };
            if k == 0 {
                law.activate(&i);
            }
            law.update(&i, &mut tau).unwrap();
            plant.step(&tau).unwrap();
        }
        let after = ALLOCS.with(|a| a.get());
        assert_eq!(after, before, "{name}: {} allocations", after - before);
    }
}
