//! meta/tasks.parquet: task texts by index, with pandas metadata as lerobot writes it.

use std::path::Path;
use std::sync::Arc;

use arrow_array::{Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use serde_json::json;

use super::LeRobotDataset;
use crate::DataError;
use crate::table;

impl LeRobotDataset {
    pub(crate) fn write_tasks(&self, path: &Path) -> Result<(), DataError> {
        // pandas metadata makes `task` the index, as lerobot reads it back.
        let pandas = json!({
            "index_columns": ["task"],
            "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
                {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
            ],
            "creator": {"library": "seed2scale", "version": env!("CARGO_PKG_VERSION")},
            "pandas_version": "2.2.3"
        });
        let schema = Schema::new(vec![Field::new("task_index", DataType::Int64, true), Field::new("task", DataType::Utf8, true)])
            .with_metadata([("pandas".to_string(), pandas.to_string())].into_iter().collect::<std::collections::HashMap<String, String>>());
        let batch = RecordBatch::try_new(
            Arc::new(schema),
            vec![Arc::new(Int64Array::from((0..self.tasks.len() as i64).collect::<Vec<_>>())), Arc::new(StringArray::from(self.tasks.clone()))],
        )
        .map_err(|error| DataError::Invalid(error.to_string()))?;
        table::write_parquet(path, &[batch])
    }
}

pub(crate) fn read_tasks(path: &Path) -> Result<Vec<String>, DataError> {
    if !path.is_file() {
        return Err(DataError::Corrupt { path: path.to_path_buf(), message: "missing".into() });
    }
    let mut tasks: Vec<(i64, String)> = Vec::new();
    for batch in table::read_parquet(path)? {
        let indices = table::i64_values(&batch, "task_index", path)?;
        let texts = table::str_values(&batch, "task", path)?;
        tasks.extend(indices.into_iter().zip(texts.into_iter().map(Option::unwrap_or_default)));
    }
    tasks.sort();
    for (expected, (index, _)) in tasks.iter().enumerate() {
        if *index != expected as i64 {
            return Err(DataError::Corrupt { path: path.to_path_buf(), message: "task indices are not 0..N".into() });
        }
    }
    Ok(tasks.into_iter().map(|(_, text)| text).collect())
}
