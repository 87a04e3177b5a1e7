//! MimicGen on a real seed: with the object where the seed had it, no noise and no
//! interpolation, the generated trial retraces the seed's tool path and succeeds; at other starts
//! it moves the grasp with the object.
#![allow(clippy::unwrap_used)]

use s2s_data::{Origin, Provenance};
use s2s_engine::mimicgen::{Generator, MimicGenSettings, Source};
use s2s_sim::ik::Ik;
use s2s_sim::{EpisodeRequest, SimModel, Task};

const TCP: std::ops::Range<usize> = 7..10;
const OBJECT: std::ops::Range<usize> = 0..3;

fn settings(noise: f64, interpolation_steps: usize) -> MimicGenSettings {
    MimicGenSettings { episodes: 1, max_attempts: 1, seed: 0, interpolation_steps, action_noise_m: noise, envs: 2, threads: 2, image_size: 16 }
}

#[test]
fn at_a_seeds_own_start_the_identity_transform_retraces_its_tool_path() {
    let sim = SimModel::load(Task::load("cylinder-to-box").unwrap()).unwrap();
    let seeds = s2s_engine::seeds::record_seeds(&sim, s2s_engine::seeds::SeedPlacement::Corners, 16, 0, 2).unwrap();
    let mut ik = Ik::new(sim.model.clone(), sim.arm_chain());
    let seed = &seeds[1];
    let source = Source::prepare(seed, 1, &mut ik).unwrap();
    assert!(source.segments.grasp.len() > 10 && source.segments.place.len() > 10, "{:?}", source.segments);
    let start = seed.provenance.start_xy_m;
    let mut generator = Generator::new(&sim, vec![source], &settings(0.0, 0)).unwrap();
    let request = EpisodeRequest { start_xy_m: start, seed: 7, provenance: Provenance::unverified(Origin::Baseline, None, 0, start) };
    let (trial, used) = generator.run(vec![request], |_| {}).unwrap().remove(0);
    assert_eq!(used, 0);
    assert_eq!(trial.frames.len(), seed.frames.len(), "no interpolation: one step per source frame");
    let worst = trial
        .frames
        .iter()
        .zip(&seed.frames)
        .map(|(a, b)| {
            let (a, b) = (&a.environment_state[TCP], &b.environment_state[TCP]);
            a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f32>().sqrt()
        })
        .fold(0.0f32, f32::max);
    assert!(worst < 0.003, "the tool path strays {worst} m from the seed's");
    assert_eq!(trial.success(), Some(true), "the retraced seed succeeds");
    assert_eq!(trial.provenance.origin, Origin::Baseline);
    assert!(trial.provenance.initial_state.is_some());
}

#[test]
fn elsewhere_the_grasp_follows_the_object() {
    let sim = SimModel::load(Task::load("cylinder-to-box").unwrap()).unwrap();
    let seeds = s2s_engine::seeds::record_seeds(&sim, s2s_engine::seeds::SeedPlacement::Corners, 16, 0, 2).unwrap();
    let mut ik = Ik::new(sim.model.clone(), sim.arm_chain());
    let source = Source::prepare(&seeds[0], 0, &mut ik).unwrap();
    let grasp_frame = source.segments.close_event;
    let mut generator = Generator::new(&sim, vec![source], &settings(0.0025, 5)).unwrap();
    let area = &sim.task.spec.start_area;
    let start = area.lerp(0.5, 0.5);
    let request = EpisodeRequest { start_xy_m: start, seed: 3, provenance: Provenance::unverified(Origin::Baseline, None, 0, start) };
    let (trial, _) = generator.run(vec![request], |_| {}).unwrap().remove(0);
    // At the close (shifted by the first interpolation), the hand is over the moved object.
    let frame = &trial.frames[grasp_frame + 5].environment_state;
    let (tcp, object) = (&frame[TCP], &frame[OBJECT]);
    let xy_error = ((tcp[0] - object[0]).powi(2) + (tcp[1] - object[1]).powi(2)).sqrt();
    assert!(xy_error < 0.02, "the hand closes {xy_error} m from the object (tcp {tcp:?}, object {object:?})");
}
