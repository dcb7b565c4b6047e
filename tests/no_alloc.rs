//! The step allocates nothing once it runs: a counting global allocator watches
//! `Simulation::step` after a warm-up, for each material and integrator, with the
//! ball pressing (contact broad phase, projection, backward Euler's contact solve)
//! and without a tool. Scratch buffers are kept between steps; an allocation in the
//! tick would be a deadline risk at 1 kHz (issue 15: bounded memory in the loop).
//! Not covered: the surface BVH's rebuild when its refit has loosened too far (a
//! new tree, now and then), and the node's loop around the step.

use palpate::scene;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_step_allocates_nothing_after_warm_up() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for (label, set) in [
        ("springs", vec!["material.model=springs"]),
        ("neo_hookean", vec!["material.model=neo_hookean"]),
        ("corotated", vec!["material.model=corotated"]),
        (
            "corotated, backward Euler",
            vec![
                "material.model=corotated",
                "solver.integrator=backward_euler",
                "solver.substeps=1",
            ],
        ),
    ] {
        for tool in [true, false] {
            let mut o: Vec<String> = set.iter().map(|s| s.to_string()).collect();
            if !tool {
                o.push("tools=[]".into());
            }
            let mut sc =
                scene::load_with(root.join("launch_configs/scenes/common_block.yaml"), &o).unwrap();
            // The press (0.5 s) with its contact set growing, then the hold.
            for _ in 0..520 {
                sc.drive_tools();
                sc.sim.step();
            }
            ALLOCATIONS.store(0, Ordering::Relaxed);
            COUNTING.store(true, Ordering::Relaxed);
            for _ in 0..50 {
                sc.drive_tools();
                sc.sim.step();
            }
            COUNTING.store(false, Ordering::Relaxed);
            let n = ALLOCATIONS.load(Ordering::Relaxed);
            assert_eq!(n, 0, "{label}, tool {tool}: {n} allocations in 50 steps");
        }
    }
}
