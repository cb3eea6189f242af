//! The tree engine's step allocates nothing: its workspace holds every buffer a step can
//! need from the moment the world is built. Counted by a global allocator, so this test
//! lives in a binary of its own.

use cpggym_env::robot::engine::contact::TreeFriction;
use cpggym_env::robot::{Engine, Robot, RobotModel, SimConfig, SimRobot, Support};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;

/// Counts the allocations of each thread while it has counting on, per thread, so that
/// the tests of this binary, which run in parallel, do not count each other's.
struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    if COUNTING.with(|c| c.get()) {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(|a| a.get());
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(|a| a.get()) - before
}

/// Steps a robot driven by swinging `goals` (a buffer of one per driven joint), a push
/// and a fall: contacts come and go, limits engage, rows are built and dropped.
fn drive(robot: &mut SimRobot, goals: &mut [f32], steps: usize) {
    for k in 0..steps {
        let t = k as f32 * 0.005;
        for (i, g) in goals.iter_mut().enumerate() {
            *g = 1.2 * (6.0 * t + i as f32).sin();
        }
        robot.set_targets(goals).expect("targets");
        if k == steps / 3 {
            robot.push(rapier3d::math::Vector::new(0.3, 0.2, 0.0));
        }
        robot.step().expect("step");
    }
}

#[test]
fn a_tree_step_allocates_nothing_in_any_support() {
    let model = Arc::new(RobotModel::bioloid().expect("model"));
    let neutral: Vec<f32> = model.joints.iter().map(|j| j.stand).collect();
    let all: Vec<usize> = (0..18).collect();
    for friction in [TreeFriction::Points, TreeFriction::Patch] {
        for support in [Support::None, Support::Rods4, Support::Rods2, Support::Arm, Support::Fixed] {
            let mut cfg = SimConfig { engine: Engine::Tree, support, ..Default::default() };
            cfg.contact.tree.friction = friction;
            let mut robot = SimRobot::new(model.clone(), cfg, &all, &neutral).expect("robot");
            let mut goals = vec![0.0f32; robot.num_joints()];
            let n = allocations_in(|| drive(&mut robot, &mut goals, 1500));
            assert_eq!(n, 0, "{support:?}, {friction:?}: {n} allocations in 1500 steps");
        }
    }
}

#[test]
fn the_counter_sees_an_allocation() {
    // The check above is only worth something if the counter counts.
    let n = allocations_in(|| {
        let v: Vec<u64> = (0..100).collect();
        std::hint::black_box(v);
    });
    assert!(n >= 1);
}
