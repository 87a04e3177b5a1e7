//! The LeRobot writer and reader on synthetic episodes: round trip, crash recovery, merge, bad
//! input.
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use std::path::Path;

use s2s_data::check::check;
use s2s_data::merge::merge;
use s2s_data::{DatasetFeatures, Episode, Frame, Image, LeRobotDataset, Origin, Outcome, Provenance};

fn features(size: u32) -> DatasetFeatures {
    DatasetFeatures {
        fps: 15,
        robot_type: "test_arm".into(),
        cameras: vec!["front".into(), "wrist".into()],
        image_height: size,
        image_width: size,
        state_names: (0..8).map(|i| format!("s{i}")).collect(),
        action_names: (0..8).map(|i| format!("a{i}")).collect(),
        environment_state_names: (0..5).map(|i| format!("e{i}")).collect(),
        world_state: Default::default(),
    }
}

/// An episode whose images are smooth gradients (so lossy video keeps them close) and whose
/// state/action encode the episode and frame.
fn episode(seed: u32, frames: usize, size: u32, instruction: &str) -> Episode {
    let image = |t: usize, camera: u32| {
        let mut rgb = Vec::with_capacity((size * size * 3) as usize);
        for y in 0..size {
            for x in 0..size {
                rgb.push(((x * 255) / size) as u8);
                rgb.push(((y * 255) / size) as u8);
                rgb.push(((t as u32 * 8 + seed * 40 + camera * 100) % 256) as u8);
            }
        }
        Image::new(size, size, rgb)
    };
    Episode {
        task: "synthetic".into(),
        instruction: instruction.into(),
        fps: 15,
        cameras: vec!["front".into(), "wrist".into()],
        frames: (0..frames)
            .map(|t| Frame {
                images: vec![image(t, 0), image(t, 1)],
                state: (0..8).map(|j| seed as f32 + t as f32 * 0.01 + j as f32).collect(),
                environment_state: (0..5).map(|j| seed as f32 * 0.5 - t as f32 * 0.03 + j as f32).collect(),
                action: (0..8).map(|j| seed as f32 - t as f32 * 0.02 + j as f32).collect(),
                timestamp_secs: t as f32 / 15.0,
            })
            .collect(),
        provenance: Provenance {
            origin: Origin::Collector,
            iteration: Some(seed),
            rollout_index: 1000 + u64::from(seed),
            start_xy_m: [0.5, -0.1],
            verdict_score: Some(7.5),
            verdict_admitted: Some(true),
            initial_state: Some(s2s_data::InitialState {
                qpos: (0..9).map(|i| f64::from(seed) + f64::from(i) * 0.125).collect(),
                qvel: vec![0.0, -1.5, f64::from(seed)],
            }),
        },
        outcome: Some(Outcome {
            success: seed.is_multiple_of(2),
            final_object_pos_m: [0.5, 0.2, 0.05],
            target_pos_m: [0.5, 0.2, 0.01],
            dropped: false,
            table_contact_steps: 3,
            success_step: Some(20),
        }),
    }
}

/// Every file below `root` with its bytes.
fn snapshot(root: &Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                files.insert(path.clone(), std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

fn assert_sound(root: &Path, episodes: u64) {
    let report = check(root).expect("opens");
    assert!(report.ok(), "{:?}", report.problems);
    assert_eq!(report.episodes, episodes);
}

#[test]
fn round_trip_keeps_frames_provenance_and_outcome() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut dataset = LeRobotDataset::create(&root, features(32)).unwrap();
    let written = vec![episode(1, 20, 32, "pick"), episode(2, 31, 32, "place")];
    assert_eq!(dataset.append(&written).unwrap(), vec![0, 1]);
    assert_eq!(dataset.append(&[episode(3, 12, 32, "pick")]).unwrap(), vec![2]);
    assert_sound(&root, 3);

    let reopened = LeRobotDataset::open(&root).unwrap();
    assert_eq!(reopened.tasks(), ["pick", "place"]);
    assert_eq!(reopened.total_frames(), 63);
    let back = reopened.read_episode(1, true).unwrap();
    assert_eq!(back.len(), 31);
    // Provenance includes the start state (qpos/qvel) and the rollout index; the task's name
    // comes back as written (not the instruction).
    assert_eq!(back.provenance, written[1].provenance);
    assert!(back.provenance.initial_state.is_some());
    assert_eq!(back.outcome, written[1].outcome);
    assert_eq!((back.task.as_str(), back.instruction.as_str()), ("synthetic", "place"));
    for (a, b) in back.frames.iter().zip(&written[1].frames) {
        assert_eq!(a.state, b.state);
        assert_eq!(a.environment_state, b.environment_state);
        assert_eq!(a.action, b.action);
        assert!((a.timestamp_secs - b.timestamp_secs).abs() < 1e-6);
        for (decoded, original) in a.images.iter().zip(&b.images) {
            let error: f64 =
                decoded.rgb.iter().zip(&original.rgb).map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs()).sum::<f64>() / original.rgb.len() as f64;
            assert!(error < 6.0, "mean absolute pixel error {error}");
        }
    }
    // Dataset stats aggregate every frame.
    let stats = reopened.dataset_stats();
    assert_eq!(stats["observation.state"].count, 63);
    assert_eq!(stats["s2s.environment_state"].count, 63);
    assert_eq!(stats["index"].max, vec![62.0]);
}

#[test]
fn an_interrupted_append_is_rolled_back_on_open() {
    for stage in ["files", "meta"] {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("ds");
        let mut dataset = LeRobotDataset::create(&root, features(16)).unwrap();
        dataset.append(&[episode(1, 10, 16, "pick")]).unwrap();
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let _ = dataset.append_with_hook(&[episode(2, 10, 16, "new task")], &mut |at| {
                if at == stage {
                    panic!("simulated crash at {at}");
                }
            });
        }));
        assert!(result.is_err());
        // Reading never acts on the journal: it says how to finish, and changes nothing.
        let before = snapshot(&root);
        let pending = LeRobotDataset::open(&root).unwrap_err().to_string();
        assert!(pending.contains("s2s data recover"), "{pending}");
        assert!(check(&root).is_err());
        assert_eq!(snapshot(&root), before, "stage {stage}");
        // Opening to write rolls back: one episode, one task, no orphan files.
        let reopened = LeRobotDataset::open_for_append(&root).unwrap();
        assert_eq!(reopened.episodes().len(), 1, "stage {stage}");
        assert_eq!(reopened.tasks(), ["pick"]);
        assert_sound(&root, 1);
        assert_eq!(s2s_data::lerobot::list_files(&root.join("data"), "parquet").unwrap().len(), 1);
        // And the next append works and lands where the rolled-back one would have.
        let mut reopened = reopened;
        reopened.append(&[episode(3, 10, 16, "pick")]).unwrap();
        assert_sound(&root, 2);
    }
}

#[test]
fn merge_reindexes_episodes_and_tasks() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (dir.path().join("a"), dir.path().join("b"), dir.path().join("c"));
    LeRobotDataset::create(&a, features(16)).unwrap().append(&[episode(1, 10, 16, "pick"), episode(2, 11, 16, "place")]).unwrap();
    LeRobotDataset::create(&b, features(16)).unwrap().append(&[episode(3, 12, 16, "stack"), episode(4, 13, 16, "pick")]).unwrap();
    let merged = merge(&[&a, &b], &c).unwrap();
    assert_eq!(merged.episodes().len(), 4);
    assert_eq!(merged.tasks(), ["pick", "place", "stack"]);
    assert_eq!(merged.total_frames(), 46);
    assert_sound(&c, 4);
    let last = merged.read_frames(3).unwrap();
    assert_eq!(last.task_index, vec![0; 13]);
    assert_eq!(last.state[0][0], 4.0);
    assert_eq!(merged.episodes()[3].dataset_from_index, 33);

    // Mismatched features and an existing output are refused, nothing written.
    let d = dir.path().join("d");
    LeRobotDataset::create(&d, features(32)).unwrap().append(&[episode(1, 10, 32, "pick")]).unwrap();
    let error = merge(&[&a, &d], &dir.path().join("e")).unwrap_err().to_string();
    assert!(error.contains("do not match"), "{error}");
    assert!(!dir.path().join("e").exists());
    assert!(merge(&[&a, &b], &c).unwrap_err().to_string().contains("already exists"));
}

#[test]
fn bad_datasets_give_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let not_a_dataset = LeRobotDataset::open(dir.path()).unwrap_err().to_string();
    assert!(not_a_dataset.contains("not a LeRobot dataset"), "{not_a_dataset}");

    let root = dir.path().join("ds");
    LeRobotDataset::create(&root, features(16)).unwrap().append(&[episode(1, 10, 16, "pick")]).unwrap();
    // Truncated data parquet: check reports the file.
    let data = root.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let report = check(&root).unwrap();
    assert!(!report.ok());
    assert!(report.problems.iter().any(|p| p.contains("file-000.parquet")), "{:?}", report.problems);
    std::fs::write(&data, &bytes).unwrap();
    // Truncated video.
    let video = root.join("videos/observation.images.front/chunk-000/file-000.mp4");
    let video_bytes = std::fs::read(&video).unwrap();
    std::fs::write(&video, &video_bytes[..video_bytes.len() / 3]).unwrap();
    let report = check(&root).unwrap();
    assert!(report.problems.iter().any(|p| p.contains("file-000.mp4")), "{:?}", report.problems);
    std::fs::write(&video, &video_bytes).unwrap();
    assert!(check(&root).unwrap().ok());
    // Unknown codebase version.
    let info_path = root.join("meta/info.json");
    let info = std::fs::read_to_string(&info_path).unwrap();
    std::fs::write(&info_path, info.replace("\"v3.0\"", "\"v2.1\"")).unwrap();
    let error = LeRobotDataset::open(&root).unwrap_err().to_string();
    assert!(error.contains("v2.1") && error.contains("info.json"), "{error}");
    std::fs::write(&info_path, info).unwrap();
    // Episodes with the wrong shape are refused before anything is written.
    let mut dataset = LeRobotDataset::open(&root).unwrap();
    let error = dataset.append(&[episode(2, 10, 32, "pick")]).unwrap_err().to_string();
    assert!(error.contains("images"), "{error}");
    assert_sound(&root, 1);
    // Creating over an existing dataset is refused.
    assert!(LeRobotDataset::create(&root, features(16)).unwrap_err().to_string().contains("refusing"));
}

/// Datasets lerobot 0.6.1 itself wrote (AV1 video, tests/fixtures, copied from ../shared/fixtures): every episode's decoded
/// frames match the pixel formula of the fixtures' README, and state/action their formula.
#[test]
fn frames_decoded_from_lerobot_written_datasets_match_their_formula() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures");
    for (name, cameras, dims) in [("lerobot-0.6.1-two-cameras", 2, 8), ("lerobot-0.6.1-one-camera-60x80", 1, 6)] {
        let dataset = LeRobotDataset::open(&fixtures.join(name)).unwrap();
        assert_eq!(dataset.features().cameras.len(), cameras, "{name}");
        for ep in 0..3u64 {
            let episode = dataset.read_episode(ep, true).unwrap();
            assert_eq!(episode.len(), 50, "{name}");
            for t in [0usize, 17, 49] {
                let frame = &episode.frames[t];
                for (camera, image) in frame.images.iter().enumerate() {
                    let base = if camera == 0 { 40.0 + 3.0 * t as f64 } else { 200.0 - 2.0 * t as f64 } + 5.0 * ep as f64;
                    let channel_mean =
                        |c: usize| image.rgb.iter().skip(c).step_by(3).map(|&v| f64::from(v)).sum::<f64>() / f64::from(image.width * image.height);
                    let green = if camera == 0 { base } else { base + 10.0 };
                    for (c, expected) in [(0, base), (1, green), (2, base)] {
                        let mean = channel_mean(c);
                        assert!(
                            (mean - expected).abs() < 3.0,
                            "{name} ep {ep} t {t} camera {camera} channel {c}: mean {mean:.1}, expected {expected}"
                        );
                    }
                }
                for j in 0..dims {
                    let state = ep as f32 + 0.01 * t as f32 + 0.1 * j as f32;
                    assert!((frame.state[j] - state).abs() < 1e-5, "{name} state");
                    assert!((frame.action[j] - (state + 0.5)).abs() < 1e-5, "{name} action");
                }
            }
        }
    }
}

/// The mean of an image's blue channel (the synthetic episodes encode frame, seed and camera in
/// it, 8 apart from one frame to the next).
fn mean_blue(image: &Image) -> f64 {
    image.rgb.chunks(3).map(|p| f64::from(p[2])).sum::<f64>() / f64::from(image.width * image.height)
}

#[test]
fn appends_pack_into_the_last_files_and_every_episode_reads_back_in_place() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut dataset = LeRobotDataset::create(&root, features(32)).unwrap();
    // 13, 16, 19, ... frames at 15 fps: no episode lasts a whole number of milliseconds, so a
    // join that took each part's duration from its MP4 header would move the frames after it.
    let written: Vec<Episode> = (0..5).map(|seed| episode(seed, 13 + seed as usize * 3, 32, if seed % 2 == 0 { "pick" } else { "place" })).collect();
    for (index, episode) in written.iter().enumerate() {
        assert_eq!(dataset.append(std::slice::from_ref(episode)).unwrap(), vec![index as u64]);
    }
    assert_sound(&root, 5);
    // Every frame of the packed videos at index / fps, as lerobot looks frames up.
    for video in s2s_data::lerobot::list_files(&root.join("videos"), "mp4").unwrap() {
        let times = s2s_data::video::frame_times(&video).unwrap();
        assert_eq!(times.len(), written.iter().map(Episode::len).sum::<usize>());
        for (index, time) in times.iter().enumerate() {
            assert!((time - index as f64 / 15.0).abs() < 1e-4, "{}: frame {index} at {time}", video.display());
        }
    }
    // One file of each kind, as lerobot packs its own (all are far under the size limits).
    let count = |sub: &str, ext: &str| s2s_data::lerobot::list_files(&root.join(sub), ext).unwrap().len();
    assert_eq!((count("data", "parquet"), count("meta/episodes", "parquet"), count("videos", "mp4")), (1, 1, 2));
    let reopened = LeRobotDataset::open(&root).unwrap();
    for (index, original) in written.iter().enumerate() {
        let back = reopened.read_episode(index as u64, true).unwrap();
        assert_eq!(back.len(), original.len());
        assert_eq!(back.provenance, original.provenance);
        for (t, (frame, expected)) in back.frames.iter().zip(&original.frames).enumerate() {
            assert_eq!(frame.state, expected.state);
            assert_eq!(frame.action, expected.action);
            for (image, wanted) in frame.images.iter().zip(&expected.images) {
                // Lossy video, but the frame is the right one (its neighbours differ by 8).
                let (got, want) = (mean_blue(image), mean_blue(wanted));
                assert!((got - want).abs() < 3.0, "episode {index} frame {t}: mean blue {got:.1}, written {want:.1}");
            }
        }
    }
    // A limit of 0 MB in info.json: the next append starts new files.
    let info_path = root.join("meta/info.json");
    let mut info: serde_json::Value = serde_json::from_slice(&std::fs::read(&info_path).unwrap()).unwrap();
    info["video_files_size_in_mb"] = serde_json::json!(0);
    std::fs::write(&info_path, serde_json::to_vec_pretty(&info).unwrap()).unwrap();
    let mut dataset = LeRobotDataset::open_for_append(&root).unwrap();
    dataset.append(&[episode(9, 10, 32, "pick")]).unwrap();
    assert_eq!((count("data", "parquet"), count("videos", "mp4")), (2, 4));
    assert_sound(&root, 6);
}

#[test]
fn a_packing_append_cut_after_its_commit_finishes_on_recovery() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut dataset = LeRobotDataset::create(&root, features(16)).unwrap();
    dataset.append(&[episode(1, 10, 16, "pick")]).unwrap();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let _ = dataset.append_with_hook(&[episode(2, 10, 16, "place")], &mut |at| {
            if at == "commit" {
                panic!("simulated crash after the commit");
            }
        });
    }));
    assert!(result.is_err());
    // info.json has committed; the replaced files are still there, so reading refuses.
    assert!(LeRobotDataset::open(&root).unwrap_err().to_string().contains("s2s data recover"));
    let reopened = LeRobotDataset::open_for_append(&root).unwrap();
    assert_eq!(reopened.episodes().len(), 2);
    assert_eq!(reopened.tasks(), ["pick", "place"]);
    assert_sound(&root, 2);
    let count = |sub: &str, ext: &str| s2s_data::lerobot::list_files(&root.join(sub), ext).unwrap().len();
    assert_eq!((count("data", "parquet"), count("meta/episodes", "parquet"), count("videos", "mp4")), (1, 1, 2));
    assert_eq!(reopened.read_episode(0, false).unwrap().frames[3].state, episode(1, 10, 16, "pick").frames[3].state);
}

#[test]
fn frames_off_their_timestamps_are_named_not_packed_into_and_put_back_by_retime() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut dataset = LeRobotDataset::create(&root, features(16)).unwrap();
    dataset.append(&[episode(1, 13, 16, "pick"), episode(2, 11, 16, "pick")]).unwrap();
    // What an older build wrote: two parts joined with the durations of their MP4 headers
    // (rounded to the millisecond), so the second part's frames sit off their timestamps.
    let front = s2s_data::lerobot::list_files(&root.join("videos/observation.images.front"), "mp4").unwrap().remove(0);
    let first = dir.path().join("first.mp4");
    let second = dir.path().join("second.mp4");
    for (out, from, frames) in [(&first, 0u32, 13u64), (&second, 13, 11)] {
        let mut encoder = s2s_data::video::VideoEncoder::create(out, 16, 16, 15).unwrap();
        let frames: Vec<Image> = s2s_data::video::decode_frames(&front, f64::from(from) / 15.0, frames, 16, 16).unwrap();
        frames.iter().for_each(|frame| encoder.push(frame).unwrap());
        encoder.finish().unwrap();
    }
    let list = dir.path().join("list.txt");
    std::fs::write(&list, format!("file '{}'\nfile '{}'\n", first.display(), second.display())).unwrap();
    let status = std::process::Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "concat", "-safe", "0", "-i"])
        .arg(&list)
        .args(["-c", "copy", "-f", "mp4"])
        .arg(&front)
        .status()
        .unwrap();
    assert!(status.success());
    let off = s2s_data::video::first_frame_off_time(&front, 15, 1e-4).unwrap().expect("the header's rounding moved the second part");
    assert_eq!(off.frame, 13);
    let report = check(&root).unwrap();
    assert_eq!(report.problems.len(), 1, "{:?}", report.problems);
    assert!(report.problems[0].contains("frame 13 is at") && report.problems[0].contains("lerobot"), "{:?}", report.problems);
    // An append does not join new episodes to that file: it starts new ones, each frame in place.
    let mut dataset = LeRobotDataset::open_for_append(&root).unwrap();
    dataset.append(&[episode(3, 7, 16, "place")]).unwrap();
    let count = |sub: &str| s2s_data::lerobot::list_files(&root.join(sub), "mp4").unwrap().len();
    assert_eq!(count("videos"), 4);
    let report = check(&root).unwrap();
    assert_eq!(report.problems.len(), 1, "only the old file: {:?}", report.problems);
    // Retiming puts the old file's frames back at their timestamps, pictures unchanged.
    let dataset = LeRobotDataset::open(&root).unwrap();
    let before: Vec<Image> = s2s_data::video::decode_frames(&front, 0.0, 24, 16, 16).unwrap();
    assert_eq!(dataset.retime_videos().unwrap(), vec![front.clone()]);
    assert_sound(&root, 3);
    assert_eq!(s2s_data::video::decode_frames(&front, 0.0, 24, 16, 16).unwrap(), before);
    assert_eq!(dataset.retime_videos().unwrap(), Vec::<std::path::PathBuf>::new(), "nothing left to do");
}

#[test]
fn episodes_copied_from_another_dataset_keep_their_pictures_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let source_root = dir.path().join("rollouts");
    let mut source = LeRobotDataset::create(&source_root, features(16)).unwrap();
    // One append of three episodes (the second and third start at odd frames 13 and 24), then one
    // that packs into their files.
    let written = [episode(1, 13, 16, "pick"), episode(2, 11, 16, "place"), episode(3, 9, 16, "pick"), episode(4, 7, 16, "pick")];
    source.append(&written[..3]).unwrap();
    source.append(&written[3..]).unwrap();
    let source = LeRobotDataset::open(&source_root).unwrap();

    let root = dir.path().join("dataset");
    let mut dataset = LeRobotDataset::create(&root, features(16)).unwrap();
    dataset.append(&[episode(7, 10, 16, "pick")]).unwrap();
    let rows = |index: u64, frames: usize| {
        let mut episode = source.read_episode(index, false).unwrap();
        episode.frames.truncate(frames);
        (index, episode)
    };
    // Cut after 8 frames, whole, whole; then one more append (packing into the new files).
    assert_eq!(dataset.append_copied(&source, &[rows(1, 8), rows(2, 9), rows(3, 7)]).unwrap(), vec![1, 2, 3]);
    assert_eq!(dataset.append_copied(&source, &[rows(0, 5)]).unwrap(), vec![4]);
    assert_sound(&root, 5);
    let count = |sub: &str| s2s_data::lerobot::list_files(&root.join(sub), "mp4").unwrap().len();
    assert_eq!(count("videos"), 2, "packed into one file per camera");
    let dataset = LeRobotDataset::open(&root).unwrap();
    for (copy, (from, frames)) in [(1u64, (1u64, 8usize)), (2, (2, 9)), (3, (3, 7)), (4, (0, 5))] {
        let back = dataset.read_episode(copy, true).unwrap();
        let original = source.read_episode(from, true).unwrap();
        assert_eq!(back.len(), frames);
        assert_eq!(back.provenance, original.provenance);
        assert_eq!(back.outcome, original.outcome);
        // The same packets, so the same decoded pictures, to the bit.
        assert_eq!(back.frames, original.frames[..frames], "episode {copy}");
        let stats = &dataset.episodes()[copy as usize].stats["observation.images.front"];
        assert_eq!(stats.count, frames as u64);
        assert_eq!(stats.mean, source.episodes()[from as usize].stats["observation.images.front"].mean);
    }

    // Not copyable: more frames than the episode has, another image size, or a video that does
    // not start the episode at a keyframe (as older builds wrote them); nothing is written.
    assert!(!dataset.can_copy_from(&source, &[(1, 5), (2, 10)]).unwrap());
    let other = LeRobotDataset::create(&dir.path().join("other"), features(32)).unwrap();
    assert!(!other.can_copy_from(&source, &[(1, 5)]).unwrap());
    assert!(dataset.can_copy_from(&source, &[(1, 11), (2, 9)]).unwrap());
    let front = s2s_data::lerobot::list_files(&source_root.join("videos/observation.images.front"), "mp4").unwrap().remove(0);
    let pictures: Vec<Image> = s2s_data::video::decode_frames(&front, 0.0, 40, 16, 16).unwrap();
    let mut encoder = s2s_data::video::VideoEncoder::create(&front, 16, 16, 15).unwrap();
    pictures.iter().for_each(|frame| encoder.push(frame).unwrap());
    encoder.finish().unwrap();
    assert!(!dataset.can_copy_from(&source, &[(1, 5)]).unwrap(), "frame 13 is not a keyframe without forcing one");
    let before = snapshot(&root);
    let mut dataset = LeRobotDataset::open_for_append(&root).unwrap();
    let error = dataset.append_copied(&source, &[rows(1, 5)]).unwrap_err().to_string();
    assert!(error.contains("cannot be copied") && error.contains("episode 1 (5 frames)"), "{error}");
    assert_eq!(snapshot(&root), before);
}
