//! The finished surface along the path (docs/model.md §16): each batch's
//! (and, with `--keep all`, the run's) `stations.parquet`, one row per
//! variant with its error at every station, and `profile.parquet`, one row
//! per station with the error's statistics across the variants. Both
//! schemas, their writers and readers are here.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{
    Array, ArrayRef, BooleanArray, Float32Array, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array,
};
use arrow_schema::{ArrowError, DataType, Schema, SchemaRef};

use super::columns::{column, field, opt, stat_columns, StatColumn};
use super::files::{PROFILE_FILE, STATIONS_FILE};
use super::metadata::RunMetadata;
use super::parquet::{columns_reader, read_table, stream_files, write_built, write_stream_atomic};
use super::OutputError;
use crate::model::surface::SurfaceLayout;
use crate::model::VariantOutcome;
use crate::stats::profile::StationStats;

/// The column of station `i` in `stations.parquet`.
pub fn station_column(i: usize) -> String {
    format!("station_{i:05}")
}

/// Schema of `stations.parquet` for `n` stations.
pub(crate) fn stations_schema(n: usize) -> SchemaRef {
    let mut fields = vec![field("variant", DataType::UInt64, false, "", "variant index")];
    fields.extend((0..n).map(|i| {
        field(
            &station_column(i),
            DataType::Float32,
            true,
            "m",
            "finished-surface error at this station (profile.parquet's row `station`): stock + casting offset - removal depth; null if the variant failed",
        )
    }));
    Arc::new(Schema::new(fields))
}

/// The `stations.parquet` batch of `outcomes`, their errors at the
/// stations given by `errors` (one vector per outcome; empty: failed).
pub(crate) fn stations_batch(
    n_stations: usize,
    outcomes: &[VariantOutcome],
    errors: &[Vec<f64>],
) -> Result<RecordBatch, ArrowError> {
    let mut columns: Vec<ArrayRef> = vec![Arc::new(UInt64Array::from_iter_values(
        outcomes.iter().map(|o| o.index),
    ))];
    columns.extend((0..n_stations).map(|i| {
        Arc::new(
            errors
                .iter()
                .map(|e| e.get(i).map(|&x| x as f32))
                .collect::<Float32Array>(),
        ) as ArrayRef
    }));
    RecordBatch::try_new(stations_schema(n_stations), columns)
}

/// The errors at stations `stations` of every row of `files`, in file and
/// row order, one vector per station (NaN: the variant failed).
pub(crate) fn read_station_columns(
    files: &[PathBuf],
    stations: std::ops::Range<usize>,
) -> Result<Vec<Vec<f32>>, OutputError> {
    let names: Vec<String> = stations.clone().map(station_column).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut out: Vec<Vec<f32>> = vec![Vec::new(); names.len()];
    for path in files {
        for batch in columns_reader(path, 65_536, &names)? {
            let batch = batch.map_err(|source| OutputError::Arrow {
                path: path.clone(),
                source,
            })?;
            for (values, name) in out.iter_mut().zip(&names) {
                let c = column::<Float32Array>(&batch, name).map_err(|message| OutputError::Invalid {
                    path: path.clone(),
                    message,
                })?;
                values.extend((0..c.len()).map(|r| if c.is_null(r) { f32::NAN } else { c.value(r) }));
            }
        }
    }
    Ok(out)
}

/// Streams station `i`'s errors of every row of `files`, in file and row
/// order, to `visit` (NaN: the variant failed).
pub(crate) fn for_each_station_error(
    files: &[PathBuf],
    i: usize,
    mut visit: impl FnMut(f32),
) -> Result<(), OutputError> {
    let name = station_column(i);
    for path in files {
        for batch in columns_reader(path, 65_536, &[name.as_str()])? {
            let batch = batch.map_err(|source| OutputError::Arrow {
                path: path.clone(),
                source,
            })?;
            let c = column::<Float32Array>(&batch, &name).map_err(|message| OutputError::Invalid {
                path: path.clone(),
                message,
            })?;
            (0..c.len()).for_each(|r| visit(if c.is_null(r) { f32::NAN } else { c.value(r) }));
        }
    }
    Ok(())
}

/// Writes the run's `stations.parquet`: the batch (or shard) files' rows, in order.
pub(crate) fn write_stations(
    dir: &Path,
    files: &[PathBuf],
    n: usize,
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    write_stream_atomic(dir, STATIONS_FILE, stations_schema(n), meta, &mut stream_files(files))
}

/// Where each station lies: what `profile.parquet` says of it besides its
/// statistics (a merge reads it back from a shard's file).
#[derive(Clone, Debug, PartialEq)]
pub struct StationPlaces {
    pub segment: Vec<u32>,
    pub segment_name: Vec<String>,
    /// Path position, m from the path's start.
    pub position: Vec<f64>,
    pub judged: Vec<bool>,
}

impl StationPlaces {
    pub fn of(layout: &SurfaceLayout, names: &[String]) -> Self {
        StationPlaces {
            segment: layout.stations.iter().map(|s| s.segment as u32).collect(),
            segment_name: layout.stations.iter().map(|s| names[s.segment].clone()).collect(),
            position: layout.stations.iter().map(|s| s.position).collect(),
            judged: layout.stations.iter().map(|s| s.judged).collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
}

/// The statistic columns of `profile.parquet`, after `station`,
/// `segment`, `segment_name`, `position`, `judged`, `n_variants`, `n_failed`.
const PROFILE_STAT_COLUMNS: [StatColumn<StationStats>; 13] = stat_columns![
    error_p01(
        "m",
        "1 % quantile of the finished-surface error (stock + casting offset - removal depth)"
    ),
    error_p50("m", "median of the error"),
    error_p99("m", "99 % quantile of the error"),
    error_mean("m", "mean of the error"),
    error_sd("m", "sample sd of the error"),
    band_min(
        "m",
        "the band's lower side, -surface.tolerance_below (null on air moves)"
    ),
    band_max(
        "m",
        "the band's upper side, surface.tolerance_above (null on air moves)"
    ),
    share(
        p_below,
        p_below_lo,
        p_below_hi,
        "share of variants whose error here is below band_min: too much removed (undersize)"
    ),
    share(
        p_above,
        p_above_lo,
        p_above_hi,
        "share of variants whose error here is above band_max: too little removed (casting skin left, oversize)"
    ),
];

/// Schema of `profile.parquet`.
pub(crate) fn profile_schema() -> SchemaRef {
    let mut fields = vec![
        field(
            "station",
            DataType::UInt32,
            false,
            "",
            "station index along the path, from 0 (the column station_NNNNN of stations.parquet)",
        ),
        field(
            "segment",
            DataType::UInt32,
            false,
            "",
            "the segment the station lies on",
        ),
        field("segment_name", DataType::Utf8, false, "", "segment name in the study"),
        field(
            "position",
            DataType::Float64,
            false,
            "m",
            "path position of the station from the path's start, along the surface",
        ),
        field(
            "judged",
            DataType::Boolean,
            false,
            "",
            "on a contact segment: the band is judged here (false on air moves)",
        ),
        field("n_variants", DataType::UInt64, false, "", "variants integrated"),
        field(
            "n_failed",
            DataType::UInt64,
            false,
            "",
            "variants that failed numerically (excluded)",
        ),
    ];
    fields.extend(PROFILE_STAT_COLUMNS.iter().map(StatColumn::field));
    Arc::new(Schema::new(fields))
}

fn profile_batch(places: &StationPlaces, stats: &[StationStats]) -> Result<RecordBatch, ArrowError> {
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from_iter_values(0..stats.len() as u32)),
        Arc::new(UInt32Array::from(places.segment.clone())),
        Arc::new(StringArray::from_iter_values(places.segment_name.iter())),
        Arc::new(Float64Array::from(places.position.clone())),
        Arc::new(BooleanArray::from(places.judged.clone())),
        Arc::new(UInt64Array::from_iter_values(stats.iter().map(|s| s.n_variants))),
        Arc::new(UInt64Array::from_iter_values(stats.iter().map(|s| s.n_failed))),
    ];
    columns.extend(PROFILE_STAT_COLUMNS.iter().map(|c| opt(stats.iter().map(c.get))));
    RecordBatch::try_new(profile_schema(), columns)
}

/// Writes `dir/profile.parquet` atomically.
pub(crate) fn write_profile(
    dir: &Path,
    places: &StationPlaces,
    stats: &[StationStats],
    meta: &RunMetadata,
) -> Result<PathBuf, OutputError> {
    write_built(dir, PROFILE_FILE, profile_batch(places, stats), meta)
}

/// The finished surface along the path: where each station lies and its statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    pub places: StationPlaces,
    pub stats: Vec<StationStats>,
}

/// `profile.parquet` read back.
pub struct ProfileTable {
    pub metadata: RunMetadata,
    pub profile: Profile,
}

/// Reads a `profile.parquet` whole; an error names the file.
pub fn read_profile(path: &Path) -> Result<ProfileTable, OutputError> {
    let table = read_table(path)?;
    let invalid = |message: String| OutputError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let batch =
        arrow_select::concat::concat_batches(&table.schema, &table.batches).map_err(|source| OutputError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
    let read = || -> Result<(StationPlaces, Vec<StationStats>), String> {
        let segment = column::<UInt32Array>(&batch, "segment")?;
        let position = column::<Float64Array>(&batch, "position")?;
        let judged = column::<BooleanArray>(&batch, "judged")?;
        let n = |name: &str| column::<UInt64Array>(&batch, name);
        let (n_variants, n_failed) = (n("n_variants")?, n("n_failed")?);
        let places = StationPlaces {
            segment: segment.values().to_vec(),
            segment_name: super::columns::names(&batch, "segment_name")?,
            position: position.values().to_vec(),
            judged: (0..batch.num_rows()).map(|r| judged.value(r)).collect(),
        };
        let columns: Vec<&Float64Array> = PROFILE_STAT_COLUMNS
            .iter()
            .map(|c| column::<Float64Array>(&batch, c.name))
            .collect::<Result<_, _>>()?;
        let stats = (0..batch.num_rows())
            .map(|r| {
                let mut s = StationStats {
                    n_variants: n_variants.value(r),
                    n_failed: n_failed.value(r),
                    ..StationStats::default()
                };
                for (spec, c) in PROFILE_STAT_COLUMNS.iter().zip(&columns) {
                    (spec.set)(&mut s, (!c.is_null(r)).then(|| c.value(r)));
                }
                s
            })
            .collect();
        Ok((places, stats))
    };
    let (places, stats) = read().map_err(invalid)?;
    Ok(ProfileTable {
        metadata: table.metadata,
        profile: Profile { places, stats },
    })
}
