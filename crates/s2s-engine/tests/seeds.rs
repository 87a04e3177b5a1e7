//! The seed protocol: on every built-in task the scripted expert succeeds from both placements,
//! and each seed starts where its placement says.
#![allow(clippy::unwrap_used)]

use s2s_data::Origin;
use s2s_engine::seeds::{SeedPlacement, record_seeds};
use s2s_sim::{SimModel, Task};

#[test]
fn every_task_records_four_successful_seeds_at_each_placement() {
    for name in ["cylinder-to-box", "chip-to-basket", "can-stacking"] {
        let sim = SimModel::load(Task::load(name).unwrap()).unwrap();
        for placement in [SeedPlacement::Corners, SeedPlacement::Centres] {
            let seeds = record_seeds(&sim, placement, 16, 0, 2).unwrap();
            let expected = placement.starts(&sim.task.spec.start_area);
            assert_eq!(seeds.len(), 4);
            for (index, (seed, start)) in seeds.iter().zip(expected).enumerate() {
                assert_eq!(seed.success(), Some(true), "{name}, {}: seed {index} failed", placement.name());
                assert_eq!(seed.provenance.origin, Origin::Seed);
                assert_eq!(seed.provenance.start_xy_m, start);
                // The object really starts there: environment_state begins with its position.
                let object = &seed.frames[0].environment_state[0..2];
                assert!(
                    (f64::from(object[0]) - start[0]).abs() < 2e-3 && (f64::from(object[1]) - start[1]).abs() < 2e-3,
                    "{name}: {object:?} vs {start:?}"
                );
            }
        }
    }
}

#[test]
fn placements_parse_from_their_names_and_nothing_else() {
    assert_eq!("centres".parse::<SeedPlacement>(), Ok(SeedPlacement::Centres));
    assert_eq!("corners".parse::<SeedPlacement>(), Ok(SeedPlacement::Corners));
    let error = "center".parse::<SeedPlacement>().unwrap_err();
    assert!(error.contains("\"center\"") && error.contains("centres"), "{error}");
}
