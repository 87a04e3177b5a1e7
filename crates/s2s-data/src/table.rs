//! Small helpers over arrow and parquet: building the list columns lerobot uses, reading columns
//! back by name, and writing a parquet file.

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{BooleanBuilder, Float64Builder, Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{
    Array, ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array, LargeStringArray, ListArray, RecordBatch, StringArray,
    UInt64Array,
};
use arrow_schema::{DataType, Field};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use crate::DataError;

/// The inner field name lerobot's (pyarrow's) lists carry.
pub const ELEMENT: &str = "element";

pub fn list_f64(rows: &[Vec<f64>]) -> ArrayRef {
    let mut builder = ListBuilder::new(Float64Builder::new()).with_field(Field::new(ELEMENT, DataType::Float64, true));
    for row in rows {
        builder.values().append_slice(row);
        builder.append(true);
    }
    Arc::new(builder.finish())
}

/// Per-channel image statistics, each value wrapped as `[[v]]` (shape `[C, 1, 1]`).
pub fn list3_f64(rows: &[Vec<f64>]) -> ArrayRef {
    let inner = ListBuilder::new(Float64Builder::new()).with_field(Field::new(ELEMENT, DataType::Float64, true));
    let middle =
        ListBuilder::new(inner).with_field(Field::new(ELEMENT, DataType::List(Arc::new(Field::new(ELEMENT, DataType::Float64, true))), true));
    let middle_type = middle_list_type();
    let mut builder = ListBuilder::new(middle).with_field(Field::new(ELEMENT, middle_type, true));
    for row in rows {
        for &value in row {
            let channel = builder.values();
            channel.values().values().append_value(value);
            channel.values().append(true);
            channel.append(true);
        }
        builder.append(true);
    }
    Arc::new(builder.finish())
}

fn middle_list_type() -> DataType {
    DataType::List(Arc::new(Field::new(ELEMENT, DataType::List(Arc::new(Field::new(ELEMENT, DataType::Float64, true))), true)))
}

pub fn list_i64(rows: &[Vec<i64>]) -> ArrayRef {
    let mut builder = ListBuilder::new(Int64Builder::new()).with_field(Field::new(ELEMENT, DataType::Int64, true));
    for row in rows {
        builder.values().append_slice(row);
        builder.append(true);
    }
    Arc::new(builder.finish())
}

pub fn list_str(rows: &[Vec<String>]) -> ArrayRef {
    let mut builder = ListBuilder::new(StringBuilder::new()).with_field(Field::new(ELEMENT, DataType::Utf8, true));
    for row in rows {
        for value in row {
            builder.values().append_value(value);
        }
        builder.append(true);
    }
    Arc::new(builder.finish())
}

pub fn opt_f64(values: &[Option<f64>]) -> ArrayRef {
    Arc::new(Float64Array::from(values.to_vec()))
}

pub fn opt_i64(values: &[Option<i64>]) -> ArrayRef {
    Arc::new(Int64Array::from(values.to_vec()))
}

pub fn opt_bool(values: &[Option<bool>]) -> ArrayRef {
    let mut builder = BooleanBuilder::new();
    for value in values {
        builder.append_option(*value);
    }
    Arc::new(builder.finish())
}

/// Writes `batches` (one row group each) to `path` with snappy compression, and fsyncs it.
pub fn write_parquet(path: &Path, batches: &[RecordBatch]) -> Result<(), DataError> {
    let schema = batches.first().map(|batch| batch.schema()).ok_or_else(|| DataError::Invalid("nothing to write".into()))?;
    let file = crate::fsutil::create_fresh(path)?;
    let props = WriterProperties::builder().set_compression(Compression::SNAPPY).build();
    // A failed write (a full disk) is a failure of this machine, not damage to the input.
    let failed = |error: parquet::errors::ParquetError| DataError::Io { path: path.to_path_buf(), source: std::io::Error::other(error.to_string()) };
    let mut writer = ArrowWriter::try_new(file.try_clone().map_err(DataError::io(path))?, schema, Some(props)).map_err(failed)?;
    for batch in batches {
        writer.write(batch).map_err(failed)?;
        writer.flush().map_err(failed)?;
    }
    writer.close().map_err(failed)?;
    file.sync_all().map_err(DataError::io(path))?;
    Ok(())
}

/// Reads a whole parquet file as record batches.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, DataError> {
    crate::fsutil::check_plain_file(path)?;
    let file = File::open(path).map_err(DataError::io(path))?;
    let corrupt = |message: String| DataError::Corrupt { path: path.to_path_buf(), message };
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|error| corrupt(format!("not a readable parquet file ({error})")))?
        .with_batch_size(8192)
        .build()
        .map_err(|error| corrupt(error.to_string()))?;
    reader.collect::<Result<Vec<_>, _>>().map_err(|error| corrupt(error.to_string()))
}

/// A column of `batch` by name, or a clear error naming file and column.
pub fn column<'a>(batch: &'a RecordBatch, name: &str, path: &Path) -> Result<&'a ArrayRef, DataError> {
    batch.column_by_name(name).ok_or_else(|| DataError::Corrupt { path: path.to_path_buf(), message: format!("missing column '{name}'") })
}

pub fn has_column(batch: &RecordBatch, name: &str) -> bool {
    batch.column_by_name(name).is_some()
}

fn type_error(path: &Path, name: &str, array: &dyn Array) -> DataError {
    DataError::Corrupt { path: path.to_path_buf(), message: format!("column '{name}' has unexpected type {}", array.data_type()) }
}

/// An integer column as i64 values (nulls read as -1).
pub fn i64_values(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<i64>, DataError> {
    let array = column(batch, name, path)?;
    if let Some(values) = array.as_any().downcast_ref::<Int64Array>() {
        return Ok((0..values.len()).map(|i| if values.is_null(i) { -1 } else { values.value(i) }).collect());
    }
    if let Some(values) = array.as_any().downcast_ref::<UInt64Array>() {
        return Ok((0..values.len()).map(|i| if values.is_null(i) { -1 } else { values.value(i) as i64 }).collect());
    }
    Err(type_error(path, name, array.as_ref()))
}

pub fn opt_i64_values(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<Option<i64>>, DataError> {
    let array = column(batch, name, path)?;
    let values = array.as_any().downcast_ref::<Int64Array>().ok_or_else(|| type_error(path, name, array.as_ref()))?;
    Ok((0..values.len()).map(|i| (!values.is_null(i)).then(|| values.value(i))).collect())
}

/// A float column (f32 or f64) as f64 values, nulls as `None`.
pub fn opt_f64_values(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<Option<f64>>, DataError> {
    let array = column(batch, name, path)?;
    if let Some(values) = array.as_any().downcast_ref::<Float64Array>() {
        return Ok((0..values.len()).map(|i| (!values.is_null(i)).then(|| values.value(i))).collect());
    }
    if let Some(values) = array.as_any().downcast_ref::<Float32Array>() {
        return Ok((0..values.len()).map(|i| (!values.is_null(i)).then(|| f64::from(values.value(i)))).collect());
    }
    Err(type_error(path, name, array.as_ref()))
}

pub fn f64_values(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<f64>, DataError> {
    Ok(opt_f64_values(batch, name, path)?.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
}

pub fn opt_bool_values(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<Option<bool>>, DataError> {
    let array = column(batch, name, path)?;
    let values = array.as_any().downcast_ref::<BooleanArray>().ok_or_else(|| type_error(path, name, array.as_ref()))?;
    Ok((0..values.len()).map(|i| (!values.is_null(i)).then(|| values.value(i))).collect())
}

pub fn str_values(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<Option<String>>, DataError> {
    let array = column(batch, name, path)?;
    if let Some(values) = array.as_any().downcast_ref::<StringArray>() {
        return Ok((0..values.len()).map(|i| (!values.is_null(i)).then(|| values.value(i).to_string())).collect());
    }
    if let Some(values) = array.as_any().downcast_ref::<LargeStringArray>() {
        return Ok((0..values.len()).map(|i| (!values.is_null(i)).then(|| values.value(i).to_string())).collect());
    }
    Err(type_error(path, name, array.as_ref()))
}

/// Each row of a (possibly nested) list or fixed-size-list column, flattened to f64 values.
pub fn nested_f64_rows(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<Vec<f64>>, DataError> {
    let array = column(batch, name, path)?;
    (0..array.len())
        .map(|row| {
            let mut out = Vec::new();
            flatten_row(array.as_ref(), row, &mut out).ok_or_else(|| type_error(path, name, array.as_ref()))?;
            Ok(out)
        })
        .collect()
}

/// String list rows (e.g. an episode's `tasks`).
pub fn str_list_rows(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<Vec<String>>, DataError> {
    let array = column(batch, name, path)?;
    let lists = array.as_any().downcast_ref::<ListArray>().ok_or_else(|| type_error(path, name, array.as_ref()))?;
    (0..lists.len())
        .map(|row| {
            let inner = lists.value(row);
            if let Some(values) = inner.as_any().downcast_ref::<StringArray>() {
                Ok((0..values.len()).map(|i| values.value(i).to_string()).collect())
            } else if let Some(values) = inner.as_any().downcast_ref::<LargeStringArray>() {
                Ok((0..values.len()).map(|i| values.value(i).to_string()).collect())
            } else {
                Err(type_error(path, name, array.as_ref()))
            }
        })
        .collect()
}

fn flatten_row(array: &dyn Array, row: usize, out: &mut Vec<f64>) -> Option<()> {
    let any = array.as_any();
    if let Some(lists) = any.downcast_ref::<ListArray>() {
        flatten_all(lists.value(row).as_ref(), out)
    } else if let Some(lists) = any.downcast_ref::<FixedSizeListArray>() {
        flatten_all(lists.value(row).as_ref(), out)
    } else {
        None
    }
}

fn flatten_all(array: &dyn Array, out: &mut Vec<f64>) -> Option<()> {
    let any = array.as_any();
    if let Some(values) = any.downcast_ref::<Float64Array>() {
        out.extend(values.values().iter().copied());
    } else if let Some(values) = any.downcast_ref::<Float32Array>() {
        out.extend(values.values().iter().map(|&v| f64::from(v)));
    } else if let Some(values) = any.downcast_ref::<Int64Array>() {
        out.extend(values.values().iter().map(|&v| v as f64));
    } else {
        for row in 0..array.len() {
            flatten_row(array, row, out)?;
        }
    }
    Some(())
}
