//! `step`, `value` and `encode_goal` never touch the heap, shown with a counting allocator.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use lavl_runtime::random::RandomArch;
use lavl_runtime::{Model, Policy};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_does_not_allocate() {
    let arch = RandomArch::antmaze();
    let blob = arch.blob(3).unwrap();
    let words = common::aligned(&blob);
    let model = Model::from_bytes(common::as_bytes(&words, blob.len())).unwrap();
    let mut policy = Box::new(Policy::new(&model));
    let obs = vec![0.3f32; arch.obs_dim];
    let goal = vec![-0.2f32; arch.obs_dim];
    let mut action = vec![0.0f32; arch.action_dim];
    let mut w = vec![0.0f32; arch.subgoal_dim];
    let nan_obs = vec![f32::NAN; arch.obs_dim];

    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..100 {
        policy.step(&obs, &goal, &mut action).unwrap();
        policy.subgoal(&obs, &goal, &mut w).unwrap();
        policy.action(&obs, &w, &mut action).unwrap();
        policy.encode_goal(&goal, &mut w).unwrap();
        let _ = policy.value(&obs, &goal).unwrap();
        let _ = policy.step(&nan_obs, &goal, &mut action).unwrap_err();
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(after - before, 0, "allocations during 600 calls");

    // The counter does count: a Vec allocates.
    let v = vec![1u8; 10];
    assert!(ALLOCS.load(Ordering::SeqCst) > after);
    drop(v);
}
