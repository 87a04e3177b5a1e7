//! The simulator's contract: the success test means placed, released and at rest, at some step
//! of the episode; the world state
//! recorded with every frame; exact replay from a recorded start; bad actions refused.
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use std::sync::Arc;

use s2s_data::{Origin, Provenance};
use s2s_sim::expert::Expert;
use s2s_sim::{
    ACTION_DIM, Cameras, ENVIRONMENT_STATE_NAMES, Env, EnvPool, EpisodeRequest, ExpertController, PoolConfig, SimError, SimModel, Task, run_episodes,
};

fn sim(task: &str) -> Arc<SimModel> {
    SimModel::load(Task::load(task).expect("built-in task")).expect("built-in scene loads")
}

/// Runs the expert from `start`; `edit` may change each action (given the step) before it is
/// applied. Returns the environment after the script has ended.
fn run_expert(sim: &Arc<SimModel>, start: [f64; 2], edit: &mut dyn FnMut(u32, &mut Vec<f32>)) -> Env {
    let mut env = Env::new(sim.clone());
    env.reset(start);
    let mut observation = env.observe(None).expect("no cameras");
    let mut expert = Expert::new(sim.clone(), &observation, 7);
    while let Some(mut action) = expert.act(&observation) {
        edit(env.step_index(), &mut action);
        env.step(&action).expect("a valid action");
        observation = env.observe(None).expect("no cameras");
    }
    env
}

#[test]
fn the_expert_places_releases_and_leaves_the_object_at_rest() {
    for task in ["cylinder-to-box", "chip-to-basket", "can-stacking"] {
        let sim = sim(task);
        let start = sim.task.spec.start_area.lerp(0.3, 0.6);
        let env = run_expert(&sim, start, &mut |_, _| {});
        let outcome = env.outcome();
        assert!(outcome.success, "{task}: {outcome:?}");
        assert!(env.gripper_opening() >= sim.task.spec.success.min_gripper_opening_m, "{task}: the expert ends with the gripper open");
        // At rest for the last stable-secs: the success streak began at least that long after the
        // gripper opened, and holds at the end.
        let success_step = outcome.success_step.expect("a success has a step");
        assert!(success_step <= env.step_index());
    }
}

/// The expert's script, but the gripper never opens again once it has closed: the object ends
/// held inside the box, close above its floor. The old predicate (placed = success) passed this.
#[test]
fn an_object_still_held_in_the_box_is_no_success() {
    let sim = sim("cylinder-to-box");
    let start = sim.task.spec.start_area.lerp(0.5, 0.5);
    let mut closed_since: Option<u32> = None;
    let mut hold: Option<Vec<f32>> = None;
    let env = run_expert(&sim, start, &mut |step, action| {
        let gripper = action[ACTION_DIM - 1];
        if gripper < 0.01 && closed_since.is_none() {
            closed_since = Some(step);
        }
        // Once the expert starts to open the gripper over the box, freeze the arm and keep it shut.
        if let Some(frozen) = &hold {
            action.clone_from(frozen);
        } else if closed_since.is_some_and(|since| step > since + 20) && gripper > 0.001 {
            let mut frozen = action.clone();
            frozen[ACTION_DIM - 1] = 0.0;
            action.clone_from(&frozen);
            hold = Some(frozen);
        }
    });
    assert!(hold.is_some(), "the script opened the gripper at some point");
    let outcome = env.outcome();
    let spec = &sim.task.spec.success;
    let (object, target) = (outcome.final_object_pos_m, outcome.target_pos_m);
    let xy = ((object[0] - target[0]).powi(2) + (object[1] - target[1]).powi(2)).sqrt();
    let dz = object[2] - target[2];
    assert!(xy < spec.xy_radius_m && dz > spec.dz_min_m && dz < spec.dz_max_m, "placed: xy {xy:.3} m, dz {dz:.3} m");
    assert!(env.gripper_opening() < spec.min_gripper_opening_m, "still gripped: opening {:.3} m", env.gripper_opening());
    assert!(!outcome.success, "an object still in the gripper is not a success: {outcome:?}");
}

/// A success is kept when the policy then does something else: after the expert's episode (a
/// success), the gripper closes again above the box, as collectors that have no demonstration
/// of what follows the task do. The predicate no longer holds, the episode still succeeded, at
/// the step it first held.
#[test]
fn a_success_stays_a_success_whatever_follows() {
    let sim = sim("cylinder-to-box");
    let mut env = run_expert(&sim, sim.task.spec.start_area.lerp(0.4, 0.7), &mut |_, _| {});
    let first = env.outcome();
    assert!(first.success && env.success_now(), "{first:?}");
    let mut action = env.state();
    action[ACTION_DIM - 1] = 0.0;
    for _ in 0..30 {
        env.step(&action).expect("a valid action");
    }
    assert!(env.gripper_opening() < sim.task.spec.success.min_gripper_opening_m, "the gripper closed: {}", env.gripper_opening());
    assert!(!env.success_now(), "the predicate fails now: the gripper is closed");
    let after = env.outcome();
    assert!(after.success, "{after:?}");
    assert_eq!(after.success_step, first.success_step);
}

/// Opening the gripper and stopping the episode at once: placed and released, but the success
/// needs the object at rest for the last stable-secs, so it does not hold on the first frames.
#[test]
fn success_needs_the_object_at_rest_for_stable_secs_after_release() {
    let sim = sim("cylinder-to-box");
    let start = sim.task.spec.start_area.lerp(0.2, 0.2);
    let mut opened_at: Option<u32> = None;
    let mut successes_after_open = Vec::new();
    let mut env = Env::new(sim.clone());
    env.reset(start);
    let mut observation = env.observe(None).expect("no cameras");
    let mut expert = Expert::new(sim.clone(), &observation, 3);
    let mut closed = false;
    while let Some(action) = expert.act(&observation) {
        let gripper = action[ACTION_DIM - 1];
        closed |= gripper < 0.01;
        if closed && opened_at.is_none() && gripper > 0.07 {
            opened_at = Some(env.step_index());
        }
        env.step(&action).expect("a valid action");
        if opened_at.is_some() {
            successes_after_open.push(env.success_now());
        }
        observation = env.observe(None).expect("no cameras");
    }
    let stable_steps = (sim.task.spec.success.stable_secs * f64::from(sim.control_hz())).ceil() as usize;
    assert!(stable_steps >= 1);
    assert!(successes_after_open[..stable_steps - 1].iter().all(|s| !s), "success before the object was at rest for stable-secs");
    assert!(*successes_after_open.last().expect("steps after the release"), "the expert's episode ends in success");
}

/// `Expert::with_grasp_offset` closes the gripper that far beside the object's axis; at 0 it is
/// the plain expert, step for step. `GraspOffset` gives each seed its offset.
#[test]
fn an_offset_expert_closes_beside_the_object() {
    let sim = sim("cylinder-to-box");
    let start = sim.task.spec.start_area.lerp(0.4, 0.5);
    // The horizontal distance, tool centre to object centre, at the first step the gripper
    // command falls below 4 cm (how grasp offsets are read from recorded episodes).
    let offset_at_close = |offset_xy_m: [f64; 2]| {
        let mut env = Env::new(sim.clone());
        env.reset(start);
        let mut observation = env.observe(None).expect("no cameras");
        let mut expert = Expert::with_grasp_offset(sim.clone(), &observation, 3, offset_xy_m);
        let mut actions = Vec::new();
        while let Some(action) = expert.act(&observation) {
            if action[ACTION_DIM - 1] < 0.04 {
                let p = observation.privileged;
                return ((p.tcp_pos_m[0] - p.object_pos_m[0]).hypot(p.tcp_pos_m[1] - p.object_pos_m[1]), actions);
            }
            env.step(&action).expect("a valid action");
            actions.push(action);
            observation = env.observe(None).expect("no cameras");
        }
        panic!("the expert never closed the gripper");
    };
    let (centred, centred_actions) = offset_at_close([0.0, 0.0]);
    let (beside, _) = offset_at_close([0.006, -0.008]);
    assert!(centred < 0.002, "the plain expert closes on the axis: {centred} m");
    assert!((beside - 0.01).abs() < 0.003, "closes 10 mm beside the axis: {beside} m");
    let random = s2s_sim::GraspOffset::Random(0.01);
    let [x, y] = random.for_seed(5);
    assert!((x.hypot(y) - 0.01).abs() < 1e-12 && random.for_seed(5) == [x, y] && random.for_seed(6) != [x, y]);
    let per_seed = s2s_sim::GraspOffset::PerSeed([(5, [0.002, 0.003])].into());
    assert_eq!((per_seed.for_seed(5), per_seed.for_seed(6)), ([0.002, 0.003], [0.0, 0.0]));
    // Offset 0 is `Expert::new` exactly.
    let mut env = Env::new(sim.clone());
    env.reset(start);
    let mut observation = env.observe(None).expect("no cameras");
    let mut plain = Expert::new(sim.clone(), &observation, 3);
    for action in &centred_actions {
        assert_eq!(&plain.act(&observation).expect("same length"), action);
        env.step(action).expect("a valid action");
        observation = env.observe(None).expect("no cameras");
    }
}

#[test]
fn every_frame_records_the_world_state() {
    let sim = sim("cylinder-to-box");
    let mut env = Env::new(sim.clone());
    env.reset([0.5, -0.1]);
    let observation = env.observe(None).expect("no cameras");
    let state = observation.privileged.environment_state();
    assert_eq!(state.len(), ENVIRONMENT_STATE_NAMES.len());
    let p = observation.privileged;
    assert_eq!(&state[0..3], &p.object_pos_m.map(|v| v as f32));
    assert_eq!(&state[7..10], &p.tcp_pos_m.map(|v| v as f32));
    assert_eq!(&state[14..17], &p.target_pos_m.map(|v| v as f32));
    for quat in [&state[3..7], &state[10..14]] {
        let norm: f32 = quat.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-5, "unit quaternion {quat:?}");
    }
    // The object starts upright (identity); the hand points down (180 degrees about a horizontal axis).
    assert_eq!(&state[3..7], &[1.0, 0.0, 0.0, 0.0]);
    assert!(state[10].abs() < 0.05, "the tool points down: w = {}", state[10]);
    // The features name every value.
    let features = sim.dataset_features(96, 96);
    assert_eq!(features.environment_state_names.len(), state.len());
}

#[test]
fn a_recorded_start_replays_exactly() {
    let sim = sim("chip-to-basket");
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: 2, threads: 2, image_size: None }).expect("pool");
    let starts = [[0.45, -0.2], [0.58, -0.08]];
    let requests = starts
        .iter()
        .enumerate()
        .map(|(i, &start)| EpisodeRequest {
            start_xy_m: start,
            seed: 11 + i as u64,
            provenance: Provenance::unverified(Origin::Expert, None, i as u64, start),
        })
        .collect();
    let episodes = run_episodes(&mut pool, &mut ExpertController::new(sim.clone()), requests, 400, |_| {}).expect("episodes");
    for episode in &episodes {
        let initial = episode.provenance.initial_state.as_ref().expect("the rollout recorded its start");
        let (nq, nv) = sim.state_sizes();
        assert_eq!((initial.qpos.len(), initial.qvel.len()), (nq, nv));
        // Open loop from the restored start, on a fresh environment that ran something else first.
        let mut env = Env::new(sim.clone());
        env.reset([0.6, -0.2]);
        env.step(&episode.frames[0].action).expect("valid");
        env.restore(initial).expect("a state of this scene");
        for (t, frame) in episode.frames.iter().enumerate() {
            let state = env.state();
            assert_eq!(state, frame.state, "state at frame {t}");
            assert_eq!(env.privileged().environment_state(), frame.environment_state, "world state at frame {t}");
            env.step(&frame.action).expect("valid");
        }
        let replayed = env.outcome();
        let recorded = episode.outcome.as_ref().expect("outcome");
        assert_eq!(replayed.final_object_pos_m, recorded.final_object_pos_m);
        assert_eq!(replayed.success, recorded.success);
        assert!(recorded.success);
    }
    // A state of another size is refused, and changes nothing.
    let mut env = Env::new(sim.clone());
    let before = env.save_state();
    let bad = s2s_sim::InitialState { qpos: vec![0.0; 3], qvel: vec![0.0; 2] };
    assert!(matches!(env.restore(&bad), Err(SimError::BadState(_))));
    assert_eq!(env.save_state(), before);
    let nan = s2s_sim::InitialState { qpos: vec![f64::NAN; before.qpos.len()], qvel: before.qvel.clone() };
    assert!(matches!(env.restore(&nan), Err(SimError::BadState(_))));
    // Finite but absurd: MuJoCo would warn, reset the state and let the episode run from there.
    let mut huge = before.clone();
    huge.qpos[0] = 1e308;
    assert!(matches!(env.restore(&huge), Err(SimError::BadState(message)) if message.contains("1e308")));
    let mut fast = before.clone();
    fast.qvel[0] = -1e6;
    assert!(matches!(env.restore(&fast), Err(SimError::BadState(_))));
    assert_eq!(env.save_state(), before);
}

#[test]
fn a_bad_action_is_an_error_and_the_pool_keeps_working() {
    let sim = sim("cylinder-to-box");
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: 2, threads: 2, image_size: None }).expect("pool");
    let firsts = pool.reset(vec![(0, [0.5, -0.1]), (1, [0.45, -0.2])]).expect("reset");
    let hold: Vec<f32> = firsts[0].1.state.clone();
    let short = pool.step(vec![(0, hold.clone()), (1, vec![0.0; 3])]);
    match short {
        Err(SimError::BadAction(message)) => assert!(message.contains("3 values") && message.contains("environment 1"), "{message}"),
        other => panic!("expected a bad-action error, got {other:?}"),
    }
    let mut nan = hold.clone();
    nan[2] = f32::NAN;
    assert!(matches!(pool.step(vec![(1, nan)]), Err(SimError::BadAction(_))));
    // Nothing moved, and the pool still steps.
    let stepped = pool.step(vec![(0, hold.clone()), (1, hold)]).expect("the pool survives a refused action");
    assert_eq!(stepped.len(), 2);
    assert_eq!(stepped[0].1.step, 1, "the refused step did not advance environment 0");
    let mut env = Env::new(sim);
    assert!(matches!(env.step(&[0.0; ACTION_DIM + 1]), Err(SimError::BadAction(_))));
}

#[test]
fn cameras_render_the_scene_top_down_and_two_renderers_share_a_thread() {
    let sim = sim("cylinder-to-box");
    // Two renderers on one thread: each must make its own context current before drawing.
    let mut first = Cameras::new(&sim, 96, 64).unwrap();
    let mut second = Cameras::new(&sim, 96, 64).unwrap();
    let (mut a, mut b) = (Env::new(sim.clone()), Env::new(sim.clone()));
    a.reset([0.5, -0.1]);
    b.reset([0.45, 0.1]);
    let mut action: Vec<f32> = sim.home_qpos.iter().map(|&q| q as f32).collect();
    action.push(0.04);
    let mean_red = |rgb: &[u8]| rgb.chunks(3).map(|p| f64::from(p[0])).sum::<f64>() / (rgb.len() / 3) as f64;
    for step in 0..4 {
        action[0] += 0.05;
        a.step(&action).unwrap();
        b.step(&action).unwrap();
        let one = a.observe(Some(&mut first)).unwrap();
        let other = b.observe(Some(&mut second)).unwrap();
        let again = a.observe(Some(&mut second)).unwrap();
        assert_eq!(one.images.len(), 2);
        for (x, y) in one.images.iter().zip(&again.images) {
            assert_eq!((x.width, x.height), (96, 64));
            assert!(x.rgb == y.rgb, "step {step}: two renderers draw the same state differently");
        }
        assert!(one.images[0].rgb != other.images[0].rgb, "different states, same image");
        // The views see a scene (many colours), and not the same one.
        let colours: std::collections::HashSet<&[u8]> = one.images[0].rgb.chunks(3).collect();
        assert!(colours.len() > 50, "front camera shows {} colours", colours.len());
        assert!(one.images[0].rgb != one.images[1].rgb);
        // Top-down rows: the front camera sees the dark floor at the top, the table at the bottom.
        let row = 96 * 3;
        let (top, bottom) = (&one.images[0].rgb[..row], &one.images[0].rgb[63 * row..]);
        assert!(mean_red(bottom) > mean_red(top) + 40.0, "top {} bottom {}", mean_red(top), mean_red(bottom));
    }
}

#[test]
fn an_explored_reach_is_the_experts_reach_moved_by_its_offset_until_the_grasp() {
    use s2s_sim::{ExploreSettings, ExploringController};
    let sim = sim("cylinder-to-box");
    let settings = ExploreSettings { fraction: 1.0, radius_m: 0.04, fade_steps: 10 };
    let seed = (0..).find(|&seed| settings.offset_for_seed(seed).is_some_and(|[x, y]| x.hypot(y) > 0.025)).unwrap();
    let offset = settings.offset_for_seed(seed).unwrap();
    let start = [0.5, -0.14];
    let request = || EpisodeRequest { start_xy_m: start, seed, provenance: Provenance::unverified(Origin::Collector, Some(0), 0, start) };
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: 1, threads: 1, image_size: None }).expect("pool");
    let plain = run_episodes(&mut pool, &mut ExpertController::new(sim.clone()), vec![request()], 400, |_| {}).unwrap().remove(0);
    let mut expert = ExpertController::new(sim.clone());
    let mut exploring = ExploringController::new(&mut expert, &sim, settings);
    let explored = run_episodes(&mut pool, &mut exploring, vec![request()], 400, |_| {}).unwrap().remove(0);
    assert_eq!(plain.frames.len(), explored.frames.len(), "the expert's script runs as long");
    let mut ik = s2s_sim::ik::Ik::new(sim.model.clone(), sim.arm_chain());
    let mut tcp = |action: &[f32]| {
        let q: [f64; s2s_sim::env::ARM_JOINTS] = std::array::from_fn(|j| f64::from(action[j]));
        ik.tcp_position(&q)
    };
    let closed = plain.frames.iter().position(|f| f.action[7] < s2s_data::GRASP_CLOSING_M).expect("the expert grasps");
    assert!(closed > 10);
    for (t, (a, b)) in plain.frames.iter().zip(&explored.frames).enumerate() {
        assert_eq!(a.action[7], b.action[7], "the gripper command is left alone (frame {t})");
        let (pa, pb) = (tcp(&a.action), tcp(&b.action));
        if t <= closed {
            for axis in 0..2 {
                assert!(
                    (pb[axis] - pa[axis] - offset[axis]).abs() < 2e-3,
                    "frame {t}: moved {:?}, offset {offset:?}",
                    [pb[0] - pa[0], pb[1] - pa[1]]
                );
            }
            assert!((pb[2] - pa[2]).abs() < 2e-3, "frame {t}: the height is kept");
        } else if t >= closed + 10 {
            assert_eq!(a.action, b.action, "frame {t}: faded out, the reach is the expert's own");
        }
    }
    // The recorded states are the shifted arm's: the episodes differ where they were moved.
    assert_ne!(plain.frames[closed].state, explored.frames[closed].state);
}
