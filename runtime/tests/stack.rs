//! Upper bound on the stack that `step`, `value` and `encode_goal` use: they run on a thread
//! whose whole stack is [`STEP_STACK_BYTES`] (release; debug frames are larger). A step that
//! needed more would overflow into the guard page and abort this test binary.
//! The `Policy` itself (its scratch) is not on that stack: it is built on the main thread.

use lavl_runtime::random::RandomArch;
use lavl_runtime::{Model, Policy};

/// The bound stated in the README (release builds).
#[cfg(not(debug_assertions))]
const STEP_STACK_BYTES: usize = 16 << 10;
#[cfg(debug_assertions)]
const STEP_STACK_BYTES: usize = 256 << 10;

#[test]
fn step_value_and_encode_goal_fit_in_the_stated_stack() {
    for arch in [RandomArch::antmaze(), RandomArch::humanoid()] {
        let blob = arch.blob(5).unwrap();
        let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
        let model = Model::load_into(&blob, &mut storage).unwrap();
        let mut policy = Box::new(Policy::new(&model));
        let (obs, goal) = (vec![0.3f32; arch.obs_dim], vec![-0.2f32; arch.obs_dim]);
        let mut action = vec![0.0f32; arch.action_dim];
        let mut phi = vec![0.0f32; arch.subgoal_dim];
        std::thread::scope(|s| {
            std::thread::Builder::new()
                .stack_size(STEP_STACK_BYTES)
                .spawn_scoped(s, || {
                    policy.step(&obs, &goal, &mut action).unwrap();
                    policy.value(&obs, &goal).unwrap();
                    policy.encode_goal(&goal, &mut phi).unwrap();
                })
                .unwrap()
                .join()
                .unwrap();
        });
        assert!(action.iter().all(|a| a.is_finite()));
    }
}
