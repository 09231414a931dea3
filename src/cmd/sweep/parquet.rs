//! The sweep's table as Parquet (`sweep.parquet`): one row group, every column optional (an empty cell is
//! a null), typed by its cells: INT64 where every value is a whole number, DOUBLE where they are numbers,
//! UTF-8 strings otherwise. Uncompressed: a sweep's table is small, and every reader opens it.

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, Result};
use parquet::basic::{LogicalType, Repetition, Type as Physical};
use parquet::data_type::{ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;

use super::table::{Cell, Table};

/// Columns that hold text whatever their cells (an `error` column with no error yet).
const TEXT_COLUMNS: [&str; 4] = ["job_id", "status", "error", "skipped_methods"];

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Int,
    Double,
    Text,
}

fn kind(table: &Table, column: usize) -> Kind {
    if TEXT_COLUMNS.contains(&table.columns[column].as_str()) {
        return Kind::Text;
    }
    let cells = table.rows.iter().map(|r| &r[column]);
    let mut kind = None;
    for cell in cells {
        let k = match cell {
            Cell::Empty => continue,
            Cell::Int(_) => Kind::Int,
            Cell::Float(_) => Kind::Double,
            Cell::Text(_) => return Kind::Text,
        };
        kind = Some(match (kind, k) {
            (None, k) | (Some(Kind::Int), k) => k,
            (Some(other), _) => other,
        });
    }
    kind.unwrap_or(Kind::Double)
}

/// Writes `table` to `path`.
pub fn write(path: &Path, table: &Table) -> Result<()> {
    write_inner(path, table).with_context(|| format!("writing {}", path.display()))
}

fn write_inner(path: &Path, table: &Table) -> Result<()> {
    let kinds: Vec<Kind> = (0..table.columns.len()).map(|c| kind(table, c)).collect();
    let mut fields = Vec::with_capacity(kinds.len());
    for (name, kind) in table.columns.iter().zip(&kinds) {
        let builder = match kind {
            Kind::Int => Type::primitive_type_builder(name, Physical::INT64),
            Kind::Double => Type::primitive_type_builder(name, Physical::DOUBLE),
            Kind::Text => Type::primitive_type_builder(name, Physical::BYTE_ARRAY)
                .with_logical_type(Some(LogicalType::String)),
        };
        fields.push(Arc::new(builder.with_repetition(Repetition::OPTIONAL).build()?));
    }
    let schema = Arc::new(Type::group_type_builder("sweep").with_fields(fields).build()?);
    let props = Arc::new(
        WriterProperties::builder().set_created_by(format!("millpose {}", env!("CARGO_PKG_VERSION"))).build(),
    );
    let partial = path.with_extension("parquet.partial");
    let file = std::fs::File::create(&partial).with_context(|| format!("creating {}", partial.display()))?;
    let mut writer = SerializedFileWriter::new(file, schema, props)?;
    let mut group = writer.next_row_group()?;
    let mut column = 0;
    while let Some(mut out) = group.next_column()? {
        let cells: Vec<&Cell> = table.rows.iter().map(|r| &r[column]).collect();
        let levels: Vec<i16> = cells.iter().map(|c| i16::from(**c != Cell::Empty)).collect();
        match kinds[column] {
            Kind::Int => {
                let values: Vec<i64> =
                    cells.iter().filter_map(|c| if let Cell::Int(i) = c { Some(*i) } else { None }).collect();
                out.typed::<Int64Type>().write_batch(&values, Some(&levels), None)?;
            }
            Kind::Double => {
                let values: Vec<f64> = cells.iter().filter_map(|c| c.number()).collect();
                // A non-finite number is written as a null (it has no place in a table of figures).
                let levels: Vec<i16> = cells.iter().map(|c| i16::from(c.number().is_some())).collect();
                out.typed::<DoubleType>().write_batch(&values, Some(&levels), None)?;
            }
            Kind::Text => {
                let values: Vec<ByteArray> = (cells.iter())
                    .filter_map(|c| match c {
                        Cell::Empty => None,
                        Cell::Int(i) => Some(i.to_string()),
                        Cell::Float(x) => Some(format!("{x:?}")),
                        Cell::Text(s) => Some(s.clone()),
                    })
                    .map(|s| ByteArray::from(s.into_bytes()))
                    .collect();
                out.typed::<ByteArrayType>().write_batch(&values, Some(&levels), None)?;
            }
        }
        out.close()?;
        column += 1;
    }
    group.close()?;
    writer.close()?;
    std::fs::rename(&partial, path)
        .with_context(|| format!("renaming {} to {}", partial.display(), path.display()))?;
    Ok(())
}
