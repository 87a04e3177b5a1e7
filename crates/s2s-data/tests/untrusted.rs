//! A dataset is untrusted input: bounded fuzzing of info.json, stats.json, the episodes table
//! and the append journal. Properties: no panic; an error names the file; nothing outside the
//! dataset is touched; reading leaves the directory byte-identical; recovery deletes only
//! files no committed episode refers to.
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, Int64Array, RecordBatch};
use proptest::prelude::*;
use s2s_data::check::check;
use s2s_data::{DatasetFeatures, Episode, Frame, Image, LeRobotDataset, Origin, Provenance};
use serde_json::{Value, json};

fn features() -> DatasetFeatures {
    DatasetFeatures {
        fps: 15,
        robot_type: "fuzz_arm".into(),
        cameras: vec!["front".into()],
        image_height: 16,
        image_width: 16,
        state_names: vec!["s0".into(), "s1".into()],
        action_names: vec!["a0".into(), "a1".into()],
        environment_state_names: Vec::new(),
        world_state: Default::default(),
    }
}

fn episode(seed: u32, frames: usize, instruction: &str) -> Episode {
    Episode {
        task: "fuzz".into(),
        instruction: instruction.into(),
        fps: 15,
        cameras: vec!["front".into()],
        frames: (0..frames)
            .map(|t| Frame {
                images: vec![Image::new(16, 16, vec![(seed as u8).wrapping_mul(40).wrapping_add(t as u8); 16 * 16 * 3])],
                state: vec![seed as f32, t as f32],
                environment_state: Vec::new(),
                action: vec![t as f32, seed as f32],
                timestamp_secs: t as f32 / 15.0,
            })
            .collect(),
        provenance: Provenance::unverified(Origin::Seed, None, u64::from(seed), [0.5, 0.0]),
        outcome: None,
    }
}

/// A small sound dataset made once (two appends, two tasks), copied for every case.
fn template() -> &'static Path {
    static TEMPLATE: std::sync::OnceLock<(tempfile::TempDir, PathBuf)> = std::sync::OnceLock::new();
    let (_, root) = TEMPLATE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("ds");
        let mut dataset = LeRobotDataset::create(&root, features()).unwrap();
        // One append, so its files are file-000 (a second would pack them into file-001).
        dataset.append(&[episode(1, 4, "pick"), episode(2, 5, "place"), episode(3, 3, "pick")]).unwrap();
        (dir, root)
    });
    root
}

/// A fresh copy of the template inside `work/ds`, with a sentinel file beside it.
fn fresh(work: &Path) -> PathBuf {
    let root = work.join("ds");
    copy_dir(template(), &root);
    std::fs::write(work.join("victim.txt"), b"outside the dataset").unwrap();
    root
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// Every file below `root` with its bytes (links are recorded as their targets' names).
fn snapshot(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let entry = entry.unwrap();
            let path = entry.path();
            let kind = entry.file_type().unwrap();
            if kind.is_symlink() {
                files.insert(path.clone(), std::fs::read_link(&path).unwrap().to_string_lossy().as_bytes().to_vec());
            } else if kind.is_dir() {
                files.insert(path.clone(), b"<dir>".to_vec());
                stack.push(path);
            } else {
                files.insert(path.clone(), std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

/// Opens, checks and reads every episode of `root` without panicking; returns the first error.
fn read_everything(root: &Path) -> Result<(), String> {
    let dataset = LeRobotDataset::open(root).map_err(|e| e.to_string())?;
    let report = check(root).map_err(|e| e.to_string())?;
    for index in 0..dataset.episodes().len() as u64 {
        dataset.read_episode(index, true).map_err(|e| e.to_string())?;
    }
    if report.ok() { Ok(()) } else { Err(report.problems.join("; ")) }
}

/// Values that break naive readers: zero, negative, huge, fractional, wrong types.
fn nasty_json() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(json!(0)),
        Just(json!(-1)),
        Just(json!(1)),
        Just(json!(3)),
        Just(json!(u64::MAX)),
        Just(json!(i64::MIN)),
        Just(json!(1e300)),
        Just(json!(0.5)),
        Just(json!(null)),
        Just(json!("")),
        Just(json!("../../../etc")),
        Just(json!([0, 0, 3])),
        Just(json!([100000, 100000, 3])),
        Just(json!([16, 16])),
        Just(json!([])),
        Just(json!({})),
        any::<i64>().prop_map(|v| json!(v)),
        "[a-z./]{0,12}".prop_map(|v| json!(v)),
    ]
}

/// Sets the value at a random path of `value` (objects and arrays, up to 4 deep) to `new`.
fn mutate(value: &mut Value, choices: &[usize], new: Value) {
    let Some((&choice, rest)) = choices.split_first() else {
        *value = new;
        return;
    };
    match value {
        Value::Object(map) if !map.is_empty() => {
            let key = map.keys().nth(choice % map.len()).cloned().unwrap();
            mutate(map.get_mut(&key).unwrap(), rest, new);
        }
        Value::Array(items) if !items.is_empty() => {
            let len = items.len();
            mutate(&mut items[choice % len], rest, new);
        }
        _ => *value = new,
    }
}

fn assert_names_a_file(error: &str, root: &Path) {
    assert!(
        error.contains(&root.display().to_string())
            || error.contains("info.json")
            || error.contains(".parquet")
            || error.contains(".mp4")
            || error.contains("meta/episodes"),
        "error names no file: {error}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn a_mutated_info_json_is_an_error_naming_it_or_still_reads(choices in proptest::collection::vec(0usize..64, 1..5), new in nasty_json()) {
        let work = tempfile::tempdir().unwrap();
        let root = fresh(work.path());
        let path = root.join("meta/info.json");
        let mut info: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        mutate(&mut info, &choices, new);
        std::fs::write(&path, serde_json::to_vec(&info).unwrap()).unwrap();
        let before = snapshot(work.path());
        if let Err(error) = read_everything(&root) {
            assert_names_a_file(&error, &root);
        }
        prop_assert_eq!(snapshot(work.path()), before);
    }

    #[test]
    fn a_mutated_stats_json_never_panics(choices in proptest::collection::vec(0usize..64, 1..5), new in nasty_json()) {
        let work = tempfile::tempdir().unwrap();
        let root = fresh(work.path());
        let path = root.join("meta/stats.json");
        let mut stats: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        mutate(&mut stats, &choices, new);
        std::fs::write(&path, serde_json::to_vec(&stats).unwrap()).unwrap();
        let before = snapshot(work.path());
        if let Err(error) = read_everything(&root) {
            prop_assert!(error.contains("stats.json"), "{}", error);
        }
        prop_assert_eq!(snapshot(work.path()), before);
    }

    #[test]
    fn a_mutated_episodes_table_is_an_error_naming_it(column in 0usize..200, values in proptest::collection::vec(prop_oneof![Just(-1i64), Just(0), Just(1), Just(i64::MAX), Just(i64::MIN), Just(1 << 41), 0i64..20], 3..4)) {
        let work = tempfile::tempdir().unwrap();
        let root = fresh(work.path());
        let path = root.join("meta/episodes/chunk-000/file-000.parquet");
        let batch = read_parquet(&path);
        let index = column % batch.num_columns();
        let field = batch.schema().field(index).clone();
        let replaced: ArrayRef = match field.data_type() {
            arrow_schema::DataType::Int64 => Arc::new(Int64Array::from(values.clone())),
            arrow_schema::DataType::Float64 => Arc::new(Float64Array::from(values.iter().map(|&v| if v == i64::MIN { f64::NAN } else { v as f64 }).collect::<Vec<_>>())),
            _ => return Ok(()),
        };
        let mut columns = batch.columns().to_vec();
        columns[index] = replaced;
        let batch = RecordBatch::try_new(batch.schema(), columns).unwrap();
        write_parquet(&path, &batch);
        let before = snapshot(work.path());
        if let Err(error) = read_everything(&root) {
            assert_names_a_file(&error, &root);
        }
        prop_assert_eq!(snapshot(work.path()), before);
    }

    /// The journal of a dataset someone else made: traversal, absolute and committed paths,
    /// links, bogus counts and backups. Reading touches nothing; recovery never touches a file
    /// outside the dataset nor one a committed episode refers to.
    #[test]
    fn a_hostile_journal_deletes_nothing_it_must_not(picks in proptest::collection::vec(0usize..12, 0..5), replaced in proptest::collection::vec(0usize..12, 0..4), after in prop_oneof![Just(0u64), Just(2), Just(3), Just(4), Just(u64::MAX)], garbage in any::<bool>()) {
        let work = tempfile::tempdir().unwrap();
        let root = fresh(work.path());
        let outside = work.path().join("victim.txt");
        // An uncommitted append's own file (a dataset with a link anywhere in it is refused before
        // its journal is read: `links_at_any_depth_are_refused_by_readers_and_writers`).
        let own = root.join("data/chunk-000/file-002.parquet");
        std::fs::write(&own, b"uncommitted").unwrap();
        std::fs::create_dir_all(root.join("videos/observation.images.front/chunk-009")).unwrap();
        let pool = [
            "../victim.txt".to_string(),
            outside.display().to_string(),
            "data/chunk-000/file-000.parquet".into(),
            "data/chunk-000/file-001.parquet".into(),
            "meta/episodes/chunk-000/file-000.parquet".into(),
            "videos/observation.images.front/chunk-000/file-000.mp4".into(),
            "data/chunk-000/../../../victim.txt".into(),
            "data/chunk-000/file-002.parquet".into(),
            "data/chunk-000/file-003.parquet".into(),
            "meta/info.json".into(),
            "videos/observation.images.front/chunk-009".into(),
            "data/chunk-000/file-004.parquet".into(),
        ];
        let journal_dir = root.join("meta/.s2s-journal");
        std::fs::create_dir_all(&journal_dir).unwrap();
        let journal = if garbage {
            b"{\"new_files\": [\"../victim.txt\"".to_vec()
        } else {
            serde_json::to_vec(&json!({
                "new_files": picks.iter().map(|&i| &pool[i]).collect::<Vec<_>>(),
                "replaced_files": replaced.iter().map(|&i| &pool[i]).collect::<Vec<_>>(),
                "total_episodes_after": after,
            }))
            .unwrap()
        };
        std::fs::write(journal_dir.join("journal.json"), journal).unwrap();
        std::fs::write(journal_dir.join("info.json"), b"{\"codebase_version\": \"v3.0\", \"bogus\": true}").unwrap();

        let before = snapshot(work.path());
        let committed: Vec<PathBuf> = before.keys().filter(|p| p.starts_with(&root) && !p.starts_with(&journal_dir) && *p != &own && !p.ends_with("file-003.parquet")).cloned().collect();
        // Read-only commands: an error saying how to recover, and not one byte changed.
        let error = read_everything(&root).unwrap_err();
        prop_assert!(error.contains("s2s data recover"), "{}", error);
        prop_assert_eq!(&snapshot(work.path()), &before);
        // Recovery: validated first; whatever it decides, only uncommitted files may go.
        let result = LeRobotDataset::recover(&root);
        let after_recovery = snapshot(work.path());
        prop_assert_eq!(std::fs::read(&outside).unwrap(), b"outside the dataset".to_vec());
        for path in &committed {
            let unchanged = after_recovery.get(path) == before.get(path);
            let rebuilt = path.ends_with("meta/tasks.parquet") || path.ends_with("meta/stats.json");
            prop_assert!(unchanged || rebuilt, "{} changed", path.display());
        }
        match result {
            Ok(_) => {
                let dataset = LeRobotDataset::open(&root).unwrap();
                prop_assert_eq!(dataset.episodes().len(), 3);
                for index in 0..3 {
                    prop_assert!(dataset.read_episode(index, true).is_ok());
                }
            }
            Err(error) => {
                prop_assert!(error.to_string().contains("journal"), "{}", error);
                prop_assert_eq!(&after_recovery, &before);
            }
        }
    }
}

fn read_parquet(path: &Path) -> RecordBatch {
    let file = std::fs::File::open(path).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let batches: Vec<RecordBatch> = reader.map(Result::unwrap).collect();
    arrow_select_concat(&batches)
}

fn arrow_select_concat(batches: &[RecordBatch]) -> RecordBatch {
    assert_eq!(batches.len(), 1, "the template's episodes file is one batch");
    batches[0].clone()
}

fn write_parquet(path: &Path, batch: &RecordBatch) {
    let file = std::fs::File::create(path).unwrap();
    let mut writer = parquet::arrow::ArrowWriter::try_new(file, batch.schema(), None).unwrap();
    writer.write(batch).unwrap();
    writer.close().unwrap();
}

#[test]
fn read_only_commands_report_a_journal_planted_with_traversal_paths() {
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    let journal_dir = root.join("meta/.s2s-journal");
    std::fs::create_dir_all(&journal_dir).unwrap();
    let absolute = work.path().join("victim.txt");
    std::fs::write(
        journal_dir.join("journal.json"),
        serde_json::to_vec(&json!({"new_files": ["../victim.txt", absolute, "data/chunk-000/file-000.parquet"], "total_episodes_after": 9})).unwrap(),
    )
    .unwrap();
    std::fs::write(journal_dir.join("info.json"), b"{}").unwrap();
    let before = snapshot(work.path());
    assert!(LeRobotDataset::open(&root).unwrap_err().to_string().contains("s2s data recover"));
    assert_eq!(snapshot(work.path()), before);
    let error = LeRobotDataset::recover(&root).unwrap_err().to_string();
    assert!(error.contains("journal.json") && error.contains("victim.txt") && error.contains("nothing was changed"), "{error}");
    assert_eq!(snapshot(work.path()), before);
    // A journal naming only committed data is refused too.
    std::fs::write(
        journal_dir.join("journal.json"),
        serde_json::to_vec(&json!({"new_files": ["data/chunk-000/file-000.parquet"], "total_episodes_after": 9})).unwrap(),
    )
    .unwrap();
    let before = snapshot(work.path());
    let error = LeRobotDataset::recover(&root).unwrap_err().to_string();
    assert!(error.contains("committed"), "{error}");
    assert_eq!(snapshot(work.path()), before);
}

/// Rewrites column `name` of the parquet file at `path` (every batch) with `f`.
fn rewrite_column(path: &Path, name: &str, f: impl Fn(&ArrayRef) -> ArrayRef) {
    let file = std::fs::File::open(path).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let batches: Vec<RecordBatch> = reader
        .map(|batch| {
            let batch = batch.unwrap();
            let index = batch.schema().index_of(name).unwrap();
            let mut columns = batch.columns().to_vec();
            columns[index] = f(&columns[index]);
            RecordBatch::try_new(batch.schema(), columns).unwrap()
        })
        .collect();
    let file = std::fs::File::create(path).unwrap();
    let mut writer = parquet::arrow::ArrowWriter::try_new(file, batches[0].schema(), None).unwrap();
    for batch in &batches {
        writer.write(batch).unwrap();
    }
    writer.close().unwrap();
}

const DATA_FILE: &str = "data/chunk-000/file-000.parquet";
const VIDEO_FILE: &str = "videos/observation.images.front/chunk-000/file-000.mp4";

#[test]
fn links_planted_at_the_names_an_append_writes_are_refused_not_written_through() {
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    let victim = work.path().join("victim.txt");
    // A link at a file name the next append creates (it packs into file-001), or at a temporary
    // name its metadata goes through: the dataset is refused, and nothing is written through.
    for name in ["data/chunk-000/file-001.parquet", "meta/stats.json.tmp", "meta/info.json.tmp", "meta/tasks.parquet.tmp"] {
        let planted = root.join(name);
        std::os::unix::fs::symlink(&victim, &planted).unwrap();
        let error = LeRobotDataset::open_for_append(&root).unwrap_err().to_string();
        assert!(error.contains(name) && error.contains("symbolic link"), "{error}");
        assert_eq!(std::fs::read(&victim).unwrap(), b"outside the dataset", "an append wrote through a planted link");
        std::fs::remove_file(&planted).unwrap();
    }
    // One planted after the dataset was opened: the append checks again before it writes.
    let mut dataset = LeRobotDataset::open(&root).unwrap();
    std::os::unix::fs::symlink(&victim, root.join("meta/info.json.tmp")).unwrap();
    let error = dataset.append(&[episode(4, 6, "pick")]).unwrap_err().to_string();
    assert!(error.contains("info.json.tmp") && error.contains("symbolic link"), "{error}");
    assert_eq!(std::fs::read(&victim).unwrap(), b"outside the dataset");
    std::fs::remove_file(root.join("meta/info.json.tmp")).unwrap();
    let mut dataset = LeRobotDataset::open(&root).unwrap();
    dataset.append(&[episode(4, 6, "pick")]).unwrap();
    for name in ["meta/stats.json", "meta/info.json", "meta/tasks.parquet"] {
        assert!(std::fs::symlink_metadata(root.join(name)).unwrap().is_file(), "{name} is not a plain file");
    }
    read_everything(&root).unwrap();
    assert_eq!(LeRobotDataset::open(&root).unwrap().episodes().len(), 4);
}

#[test]
fn links_pipes_devices_and_playlists_in_a_dataset_are_refused_naming_the_file() {
    let work = tempfile::tempdir().unwrap();
    // A data file that is a link to a sound copy outside: refused, though its content is fine.
    let root = fresh(work.path());
    let outside = work.path().join("outside.parquet");
    std::fs::rename(root.join(DATA_FILE), &outside).unwrap();
    std::os::unix::fs::symlink(&outside, root.join(DATA_FILE)).unwrap();
    let error = read_everything(&root).unwrap_err();
    assert!(error.contains("symbolic link") && error.contains("file-000.parquet"), "{error}");
    let error = check(&root).unwrap_err().to_string();
    assert!(error.contains("symbolic link"), "{error}");

    // stats.json as a link to /dev/zero (endless), a data file as a pipe (a reader would block).
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    std::fs::remove_file(root.join("meta/stats.json")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", root.join("meta/stats.json")).unwrap();
    let error = check(&root).unwrap_err().to_string();
    assert!(error.contains("stats.json") && error.contains("symbolic link"), "{error}");
    std::fs::remove_file(root.join("meta/stats.json")).unwrap();
    std::fs::write(root.join("meta/stats.json"), b"{}").unwrap();
    std::fs::remove_file(root.join(DATA_FILE)).unwrap();
    let status = std::process::Command::new("mkfifo").arg(root.join(DATA_FILE)).status().unwrap();
    assert!(status.success());
    let error = LeRobotDataset::open(&root).unwrap_err().to_string();
    assert!(error.contains("not a plain file") && error.contains("file-000.parquet"), "{error}");

    // A video that is an HLS playlist naming a video outside: ffmpeg would follow it if it
    // probed the content; every reader names the format, so it is not a readable video.
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    let outside = work.path().join("outside.mp4");
    std::fs::copy(root.join(VIDEO_FILE), &outside).unwrap();
    let playlist = format!("#EXTM3U\n#EXT-X-TARGETDURATION:10\n#EXTINF:10,\n{}\n#EXT-X-ENDLIST\n", outside.display());
    std::fs::write(root.join(VIDEO_FILE), playlist).unwrap();
    let dataset = LeRobotDataset::open(&root).unwrap();
    let error = dataset.read_episode(0, true).unwrap_err().to_string();
    assert!(error.contains("file-000.mp4"), "{error}");
    assert!(s2s_data::video::probe(&root.join(VIDEO_FILE)).is_err());
    assert!(!check(&root).unwrap().ok());
}

#[test]
fn rows_the_metadata_does_not_account_for_are_refused_by_merge_and_named_by_check() {
    use arrow_array::Array;
    use arrow_array::cast::AsArray;
    // Episode 2's rows relabelled as episode 1's: a merge used to drop an episode silently.
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    rewrite_column(&root.join(DATA_FILE), "episode_index", |column| {
        let values = column.as_primitive::<arrow_array::types::Int64Type>();
        Arc::new(Int64Array::from(values.values().iter().map(|&e| if e == 2 { 1 } else { e }).collect::<Vec<_>>()))
    });
    let out = work.path().join("merged");
    let error = s2s_data::merge::merge(&[template(), &root], &out).unwrap_err().to_string();
    assert!(error.contains("file-000.parquet") && error.contains("episode"), "{error}");
    assert!(!out.exists());
    let leftovers: Vec<_> =
        std::fs::read_dir(work.path()).unwrap().map(|e| e.unwrap().file_name()).filter(|n| n.to_string_lossy().contains("merging")).collect();
    assert!(leftovers.is_empty(), "a failed merge left {leftovers:?}");
    // A video cut short is refused too, not copied into the merged dataset.
    let root = fresh(&work.path().join("cut"));
    let video = root.join(VIDEO_FILE);
    let bytes = std::fs::read(&video).unwrap();
    std::fs::write(&video, &bytes[..bytes.len() / 2]).unwrap();
    let error = s2s_data::merge::merge(&[template(), &root], &out).unwrap_err().to_string();
    assert!(error.contains("file-000.mp4"), "{error}");
    assert!(!out.exists());

    // The global index column off by 7: check names it.
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    rewrite_column(&root.join(DATA_FILE), "index", |column| {
        let values = column.as_primitive::<arrow_array::types::Int64Type>();
        Arc::new(Int64Array::from(values.values().iter().map(|&i| i + 7).collect::<Vec<_>>()))
    });
    let report = check(&root).unwrap();
    assert!(report.problems.iter().any(|p| p.contains("index 7 at frame 0")), "{:?}", report.problems);

    // A NaN action: an error naming the file and the row, for every reader.
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    rewrite_column(&root.join(DATA_FILE), "action", |column| {
        let list = column.as_fixed_size_list();
        let mut values = list.values().as_primitive::<arrow_array::types::Float32Type>().values().to_vec();
        values[3] = f32::NAN;
        let field = match list.data_type() {
            arrow_schema::DataType::FixedSizeList(field, _) => field.clone(),
            other => panic!("action is {other:?}"),
        };
        Arc::new(arrow_array::FixedSizeListArray::new(
            field,
            list.value_length(),
            Arc::new(arrow_array::Float32Array::from(values)),
            list.nulls().cloned(),
        ))
    });
    let error = LeRobotDataset::open(&root).unwrap().read_episode(0, false).unwrap_err().to_string();
    assert!(error.contains("file-000.parquet") && error.contains("row 1") && error.contains("not finite"), "{error}");
}

#[test]
fn video_spans_that_overlap_or_leave_their_file_are_named_by_check() {
    use arrow_array::cast::AsArray;
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    // Episode 1 (the second, 5 frames) made to start at 0 s too, over episode 0's frames.
    let episodes = root.join("meta/episodes/chunk-000/file-000.parquet");
    rewrite_column(&episodes, "videos/observation.images.front/from_timestamp", |c| {
        let values = c.as_primitive::<arrow_array::types::Float64Type>().values().to_vec();
        Arc::new(Float64Array::from(vec![values[0], 0.0, values[2]]))
    });
    rewrite_column(&episodes, "videos/observation.images.front/to_timestamp", |c| {
        let values = c.as_primitive::<arrow_array::types::Float64Type>().values().to_vec();
        Arc::new(Float64Array::from(vec![values[0], 5.0 / 15.0, values[2]]))
    });
    let report = check(&root).unwrap();
    assert!(report.problems.iter().any(|p| p.contains("episode 1 camera front: video starts at 0.0000 s")), "{:?}", report.problems);
}

/// Every directory below a dataset's root, shallow to deep, and one file of each kind.
const DATASET_PATHS: [&str; 11] = [
    "meta",
    "meta/episodes",
    "meta/episodes/chunk-000",
    "data",
    "data/chunk-000",
    "videos",
    "videos/observation.images.front",
    "videos/observation.images.front/chunk-000",
    "meta/info.json",
    DATA_FILE,
    VIDEO_FILE,
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// A directory or file of a dataset, at any depth, moved outside and replaced by a link to
    /// it: every reader and writer refuses the dataset naming the link, with or without an
    /// unfinished append, and nothing outside changes.
    #[test]
    fn links_at_any_depth_are_refused_by_readers_and_writers(which in 0usize..DATASET_PATHS.len(), pending in any::<bool>()) {
        let work = tempfile::tempdir().unwrap();
        let root = fresh(work.path());
        let relative = DATASET_PATHS[which];
        let outside = work.path().join("outside");
        std::fs::rename(root.join(relative), &outside).unwrap();
        std::os::unix::fs::symlink(&outside, root.join(relative)).unwrap();
        if pending && which != 0 {
            std::fs::create_dir_all(root.join("meta/.s2s-journal")).unwrap();
            std::fs::write(root.join("meta/.s2s-journal/journal.json"), b"{\"new_files\": [], \"total_episodes_after\": 3}").unwrap();
        }
        let before = snapshot(work.path());
        let refused = |error: String| error.contains("symbolic link") && error.contains(relative);
        prop_assert!(refused(LeRobotDataset::open(&root).unwrap_err().to_string()));
        prop_assert!(refused(check(&root).unwrap_err().to_string()));
        prop_assert!(refused(LeRobotDataset::open_for_append(&root).unwrap_err().to_string()));
        prop_assert!(refused(LeRobotDataset::open_or_create(&root, features()).unwrap_err().to_string()));
        let merged = work.path().join("merged");
        prop_assert!(refused(s2s_data::merge::merge(&[template(), &root], &merged).unwrap_err().to_string()));
        prop_assert!(!merged.exists());
        if pending && which != 0 {
            prop_assert!(refused(LeRobotDataset::recover(&root).unwrap_err().to_string()));
        }
        prop_assert_eq!(snapshot(work.path()), before);
    }
}

/// Re-encodes `path` in place at `width` x `height` (the same frames, for a file of the template).
fn reencode(path: &Path, filter: &str) {
    let tmp = path.with_extension("tmp.mp4");
    let status = std::process::Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y", "-i"])
        .arg(path)
        .args(["-vf", filter, "-c:v", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4"])
        .arg(&tmp)
        .status()
        .unwrap();
    assert!(status.success());
    std::fs::rename(&tmp, path).unwrap();
}

#[test]
fn a_merge_of_videos_whose_size_is_not_info_jsons_is_refused() {
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    reencode(&root.join(VIDEO_FILE), "scale=32:32");
    let out = work.path().join("merged");
    let error = s2s_data::merge::merge(&[template(), &root], &out).unwrap_err().to_string();
    assert!(error.contains("file-000.mp4") && error.contains("32x32") && error.contains("16x16"), "{error}");
    assert!(!out.exists());
    assert!(check(&root).unwrap().problems.iter().any(|p| p.contains("32x32")));
}

#[test]
fn a_merge_of_a_video_span_that_is_not_its_episode_is_refused() {
    use arrow_array::cast::AsArray;
    for value in [1e308, 100.0] {
        let work = tempfile::tempdir().unwrap();
        let root = fresh(work.path());
        rewrite_column(&root.join("meta/episodes/chunk-000/file-000.parquet"), "videos/observation.images.front/to_timestamp", |c| {
            let mut values = c.as_primitive::<arrow_array::types::Float64Type>().values().to_vec();
            values[2] = value;
            Arc::new(Float64Array::from(values))
        });
        let out = work.path().join("merged");
        let error = s2s_data::merge::merge(&[template(), &root], &out).unwrap_err().to_string();
        assert!(error.contains("episode 2 spans"), "{value}: {error}");
        assert!(!out.exists());
    }
}

#[test]
fn a_video_with_damaged_pictures_is_refused_by_check_readers_and_merge() {
    let work = tempfile::tempdir().unwrap();
    let root = fresh(work.path());
    let video = root.join(VIDEO_FILE);
    let mut bytes = std::fs::read(&video).unwrap();
    // The length prefix of the first NAL unit in the media data: "Invalid NAL unit size".
    let mdat = bytes.windows(4).position(|w| w == b"mdat").unwrap() + 4;
    bytes[mdat..mdat + 4].copy_from_slice(&[0x7f, 0xff, 0xff, 0xff]);
    std::fs::write(&video, &bytes).unwrap();
    // The container still probes: only decoding finds the damage.
    assert!(s2s_data::video::probe(&video).is_ok());
    let report = check(&root).unwrap();
    assert!(report.problems.iter().any(|p| p.contains("file-000.mp4") && p.contains("decoded")), "{:?}", report.problems);
    let error = LeRobotDataset::open(&root).unwrap().read_episode(0, true).unwrap_err().to_string();
    assert!(error.contains("file-000.mp4"), "{error}");
    let out = work.path().join("merged");
    let error = s2s_data::merge::merge(&[template(), &root], &out).unwrap_err().to_string();
    assert!(error.contains("file-000.mp4") && error.contains("decoded"), "{error}");
    assert!(!out.exists());
}

#[test]
fn stats_json_with_impossible_values_is_named_by_check() {
    let cases: [(&str, Value, &str); 4] = [
        ("std", json!([-1.0, 1.0]), "impossible"),
        ("std", json!([0.0, 0.0]), "impossible"),
        ("mean", json!([0.0, 1.0, 2.0]), "has 3 values"),
        ("max", json!([null, 1.0]), "not a finite number"),
    ];
    for (key, value, needle) in cases {
        let work = tempfile::tempdir().unwrap();
        let root = fresh(work.path());
        let path = root.join("meta/stats.json");
        let mut stats: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        // The template's state varies (min < max), so a zero std cannot be right.
        assert!(stats["observation.state"]["min"][0].as_f64() < stats["observation.state"]["max"][0].as_f64());
        stats["observation.state"][key] = value;
        std::fs::write(&path, serde_json::to_vec(&stats).unwrap()).unwrap();
        let report = check(&root).unwrap();
        assert!(report.problems.iter().any(|p| p.contains("observation.state") && p.contains(needle)), "{key}: {:?}", report.problems);
    }
    // The template's own stats pass.
    let work = tempfile::tempdir().unwrap();
    assert_eq!(check(&fresh(work.path())).unwrap().problems, Vec::<String>::new());
}
