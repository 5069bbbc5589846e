//! Parquet write → read round trip: schemas, units, metadata and values.

use arrow_array::{Array, BooleanArray, Float64Array, StringArray, UInt32Array, UInt64Array};
use grindmc::app::{run_durable, ProgressMode, RunOptions};
use grindmc::engine::cpu::CpuEngine;
use grindmc::output::files::LOCK_FILE;
use grindmc::output::files::PART_FILE;
use grindmc::output::files::RESULTS_MANIFEST;
use grindmc::output::files::SENSITIVITY_FILE;
use grindmc::output::files::{PROFILE_FILE, STATIONS_FILE};
use grindmc::output::files::{SAMPLES_FILE, SEGMENTS_FILE, VARIANTS_FILE};
use grindmc::output::parquet::read_table;
use grindmc::study::{Design, Param};

use crate::common::{load, run_cpu};

fn f64_column<'a>(batch: &'a arrow_array::RecordBatch, name: &str) -> &'a Float64Array {
    batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("column {name}"))
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap_or_else(|| panic!("{name} is Float64"))
}

/// A plain durable run of `variants` in batches of `batch_size`, every row kept.
fn options(study: &grindmc::study::Study, variants: u64, batch_size: u64) -> RunOptions {
    RunOptions {
        seed: study.seed,
        variants,
        shard: grindmc::output::description::Shard::WHOLE,
        batch_size,
        target_ci: None,
        until_decided: false,
        design: Design::Mc,
        keep: grindmc::output::description::VariantRows::All,
        force: false,
        progress: ProgressMode::Hidden,
    }
}

#[test]
fn results_round_trip_through_parquet() {
    let study = load("basin-mixer.toml");
    let results = run_cpu(&study, 12, None);
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    // The files `grindmc run` writes, compared with the in-memory run of the same seed.
    run_durable(&study, &CpuEngine::default(), &out, &options(&study, 12, 5)).expect("write");
    let n_seg = study.segments.len();

    let segments = read_table(&out.join(SEGMENTS_FILE)).expect("read segments");
    assert_eq!(segments.metadata.get("grindmc.study_sha256"), Some(study.hash.as_str()));
    assert_eq!(
        segments.metadata.get("grindmc.seed"),
        Some(study.seed.to_string().as_str())
    );
    assert_eq!(segments.metadata.get("grindmc.variants"), Some("12"));
    assert_eq!(segments.metadata.get("grindmc.backend"), Some("cpu"));
    assert_eq!(
        segments.metadata.get("grindmc.steps_per_variant"),
        Some(study.steps_per_variant().to_string().as_str())
    );
    assert!(segments.metadata.get("grindmc.integration_seconds").is_some());
    assert!(segments.metadata.get("grindmc.version").is_some());
    let field = segments.schema.field_with_name("fn_max_p99").expect("fn_max_p99");
    assert_eq!(field.metadata().get("unit").map(String::as_str), Some("N"));
    let batch = &segments.batches[0];
    assert_eq!(batch.num_rows(), n_seg);
    let names = batch
        .column_by_name("segment_name")
        .unwrap()
        .as_any()
        .downcast_ref::<StringArray>()
        .unwrap();
    // Every statistic column by its documented name (docs/output.md), against
    // the in-memory field it must hold: two columns swapped in the writer, or
    // a name given to the wrong field, fail here.
    type Stat = fn(&grindmc::stats::SegmentStats) -> Option<f64>;
    let stat_columns: [(&str, Stat); 39] = [
        ("p_loss", |s| s.p_loss),
        ("p_loss_lo", |s| s.p_loss_lo),
        ("p_loss_hi", |s| s.p_loss_hi),
        ("loss_time_mean", |s| s.loss_time_mean),
        ("longest_loss_p95", |s| s.longest_loss_p95),
        ("fn_min", |s| s.fn_min),
        ("fn_max", |s| s.fn_max),
        ("fn_min_p01", |s| s.fn_min_p01),
        ("fn_min_p05", |s| s.fn_min_p05),
        ("fn_min_p50", |s| s.fn_min_p50),
        ("fn_max_p50", |s| s.fn_max_p50),
        ("fn_max_p95", |s| s.fn_max_p95),
        ("fn_max_p99", |s| s.fn_max_p99),
        ("fn_mean_mean", |s| s.fn_mean_mean),
        ("fn_mean_sd", |s| s.fn_mean_sd),
        ("impulse_mean", |s| s.impulse_mean),
        ("impulse_sd", |s| s.impulse_sd),
        ("removal_mean", |s| s.removal_mean),
        ("removal_sd", |s| s.removal_sd),
        ("fn_max_limit", |s| s.fn_max_limit),
        ("p_over", |s| s.p_over),
        ("p_over_lo", |s| s.p_over_lo),
        ("p_over_hi", |s| s.p_over_hi),
        ("fn_min_limit", |s| s.fn_min_limit),
        ("p_under", |s| s.p_under),
        ("p_under_lo", |s| s.p_under_lo),
        ("p_under_hi", |s| s.p_under_hi),
        ("band_min", |s| s.band_min),
        ("band_max", |s| s.band_max),
        ("error_min_p01", |s| s.error_min_p01),
        ("error_min_p50", |s| s.error_min_p50),
        ("error_max_p50", |s| s.error_max_p50),
        ("error_max_p99", |s| s.error_max_p99),
        ("p_below", |s| s.p_below),
        ("p_below_lo", |s| s.p_below_lo),
        ("p_below_hi", |s| s.p_below_hi),
        ("p_above", |s| s.p_above),
        ("p_above_lo", |s| s.p_above_lo),
        ("p_above_hi", |s| s.p_above_hi),
    ];
    // Then a target and a verdict per targeted share: null here, as the
    // basin mixer has no [targets] (tests/targets.rs checks their values).
    let targeted = ["p_loss", "p_over", "p_under"];
    assert_eq!(
        batch.num_columns(),
        6 + stat_columns.len() + 2 * targeted.len(),
        "segments.parquet columns"
    );
    for share in targeted {
        for name in [format!("target_{share}"), format!("verdict_{share}")] {
            let c = batch.column_by_name(&name).unwrap_or_else(|| panic!("column {name}"));
            assert_eq!(c.null_count(), n_seg, "{name}");
        }
    }
    let durations = f64_column(batch, "duration");
    for (j, seg) in study.segments.iter().enumerate() {
        assert_eq!(names.value(j), seg.name);
        assert_eq!(
            durations.value(j),
            seg.steps as f64 * study.solver.time_step,
            "segment {j}: duration"
        );
        let s = &results.stats[j];
        for (name, get) in stat_columns {
            let c = f64_column(batch, name);
            let value = (!c.is_null(j)).then(|| c.value(j));
            assert_eq!(value, get(s), "segment {j}: {name}");
        }
    }

    // part.parquet: one row, every column by its documented name.
    let part = read_table(&out.join(PART_FILE)).expect("read part");
    let batch = &part.batches[0];
    assert_eq!(batch.num_rows(), 1);
    let count = |name: &str| {
        let c = batch.column_by_name(name).unwrap_or_else(|| panic!("column {name}"));
        c.as_any().downcast_ref::<UInt64Array>().unwrap().value(0)
    };
    assert_eq!(count("n_variants"), results.part.n_variants);
    assert_eq!(count("n_failed"), results.part.n_failed);
    type Part = fn(&grindmc::stats::PartStats) -> Option<f64>;
    let part_columns: [(&str, Part); 15] = [
        ("p_part_loss", |p| p.p_part_loss),
        ("p_part_loss_lo", |p| p.p_part_loss_lo),
        ("p_part_loss_hi", |p| p.p_part_loss_hi),
        ("p_part_over", |p| p.p_part_over),
        ("p_part_over_lo", |p| p.p_part_over_lo),
        ("p_part_over_hi", |p| p.p_part_over_hi),
        ("p_part_under", |p| p.p_part_under),
        ("p_part_under_lo", |p| p.p_part_under_lo),
        ("p_part_under_hi", |p| p.p_part_under_hi),
        ("p_part_band", |p| p.p_part_band),
        ("p_part_band_lo", |p| p.p_part_band_lo),
        ("p_part_band_hi", |p| p.p_part_band_hi),
        ("p_scrap", |p| p.p_scrap),
        ("p_scrap_lo", |p| p.p_scrap_lo),
        ("p_scrap_hi", |p| p.p_scrap_hi),
    ];
    assert_eq!(batch.num_columns(), 2 + part_columns.len() + 4, "part.parquet columns");
    for name in ["target_scrap", "verdict_scrap", "target_band", "verdict_band"] {
        let c = batch.column_by_name(name).unwrap_or_else(|| panic!("column {name}"));
        assert_eq!(c.null_count(), 1, "{name}");
    }
    for (name, get) in part_columns {
        let c = f64_column(batch, name);
        let value = (!c.is_null(0)).then(|| c.value(0));
        assert_eq!(value, get(&results.part), "part: {name}");
        assert!(value.is_some(), "part: {name} is defined for the basin mixer");
    }

    let variants = read_table(&out.join(VARIANTS_FILE)).expect("read variants");
    let batch = &variants.batches[0];
    assert_eq!(batch.num_rows(), 12 * n_seg);
    let variant = batch
        .column_by_name("variant")
        .unwrap()
        .as_any()
        .downcast_ref::<UInt64Array>()
        .unwrap();
    let segment = batch
        .column_by_name("segment")
        .unwrap()
        .as_any()
        .downcast_ref::<UInt32Array>()
        .unwrap();
    let lost = batch
        .column_by_name("lost")
        .unwrap()
        .as_any()
        .downcast_ref::<BooleanArray>()
        .unwrap();
    type Metric = fn(&grindmc::model::SegmentMetrics) -> Option<f64>;
    let metric_columns: [(&str, Metric); 9] = [
        ("loss_time", |m| Some(m.loss_time)),
        ("longest_loss", |m| Some(m.longest_loss)),
        ("first_loss", |m| m.first_loss),
        ("fn_min", |m| Some(m.fn_min)),
        ("fn_max", |m| Some(m.fn_max)),
        ("fn_rms", |m| Some(m.fn_rms)),
        ("impulse", |m| Some(m.impulse)),
        ("error_min", |m| m.error_min),
        ("error_max", |m| m.error_max),
    ];
    // variant, segment, failed, lost, the metrics, failure, failure_time.
    assert_eq!(
        batch.num_columns(),
        4 + metric_columns.len() + 2,
        "variants.parquet columns"
    );
    // The three metrics the file leaves out, derived from what the results
    // hold by the rules its schema states (docs/output.md), equal the engine's bit
    // for bit: fn_mean from the segment's duration, ft_max from the
    // variant's sampled mu, removal from the study's fixed Kp and v_belt.
    let derived = variants
        .schema
        .metadata()
        .get("grindmc.derived_metrics")
        .expect("derived metrics key");
    for name in [
        "fn_mean = impulse / duration",
        "ft_max = mu * fn_max",
        "removal = (preston * belt_speed) * impulse",
    ] {
        assert!(derived.contains(name), "{name} in {derived}");
    }
    let samples = read_table(&out.join(SAMPLES_FILE)).expect("read samples");
    let mu = f64_column(&samples.batches[0], "machine.mu");
    let (Some(Param::Fixed(kp)), Some(Param::Fixed(belt))) = (study.machine.preston, study.machine.belt_speed) else {
        panic!("the basin mixer fixes preston and belt_speed");
    };
    let mut lost_rows = 0;
    for row in 0..batch.num_rows() {
        let (v, j) = (variant.value(row) as usize, segment.value(row) as usize);
        let o = &results.outcomes[v];
        let m = o.segments[j];
        assert_eq!(lost.value(row), m.lost);
        lost_rows += m.lost as usize;
        for (name, get) in metric_columns {
            let c = f64_column(batch, name);
            let value = (!c.is_null(row)).then(|| c.value(row));
            assert_eq!(value, get(&m), "row {row}: {name}");
        }
        let impulse = f64_column(batch, "impulse").value(row);
        let fn_max = f64_column(batch, "fn_max").value(row);
        assert_eq!(impulse / durations.value(j), m.fn_mean, "row {row}: fn_mean");
        assert_eq!(mu.value(v) * fn_max, m.ft_max, "row {row}: ft_max");
        assert_eq!(Some(kp * belt * impulse), m.removal, "row {row}: removal");
    }
    assert!(
        lost_rows > 0,
        "the rows must include contact loss, so first_loss is tested with values"
    );

    let batch = &samples.batches[0];
    assert_eq!(batch.num_rows(), 12);
    assert_eq!(batch.num_columns(), 1 + study.inputs.len());
    for (k, input) in study.inputs.iter().enumerate() {
        let column = f64_column(batch, &input.key);
        let unit = samples
            .schema
            .field_with_name(&input.key)
            .unwrap()
            .metadata()
            .get("unit")
            .cloned();
        assert_eq!(unit.as_deref(), Some(input.unit).filter(|u| !u.is_empty()));
        for (row, sample) in results.samples.iter().enumerate() {
            assert_eq!(column.value(row), sample.values[k]);
        }
    }
    // The finished surface (the basin mixer has [surface]): every variant's
    // error at every station as the engine's outcome gives it (f32), and
    // each station's statistics over them.
    let layout = study.surface_layout().expect("the basin mixer has [surface]");
    let stations = read_table(&out.join(STATIONS_FILE)).expect("read stations");
    let stations = arrow_select::concat::concat_batches(&stations.schema, &stations.batches).unwrap();
    assert_eq!(
        (stations.num_rows(), stations.num_columns()),
        (12, 1 + layout.stations.len())
    );
    let profile = grindmc::output::profile::read_profile(&out.join(PROFILE_FILE))
        .expect("read profile")
        .profile;
    assert_eq!(profile.stats.len(), layout.stations.len());
    let bands = grindmc::output::path_segments::PathSegments::of(&study).band;
    for (i, place) in layout.stations.iter().enumerate() {
        let column = stations
            .column_by_name(&grindmc::output::profile::station_column(i))
            .unwrap()
            .as_any()
            .downcast_ref::<arrow_array::Float32Array>()
            .unwrap();
        let errors: Vec<f32> = results
            .outcomes
            .iter()
            .zip(&results.samples)
            .map(|(o, sample)| study.surface_errors(&layout, &sample.values, &o.probes)[i] as f32)
            .collect();
        assert_eq!(column.values().to_vec(), errors, "station {i}");
        let band = bands[place.segment].filter(|_| place.judged);
        let expected = grindmc::stats::profile::station_statistics(&errors, band);
        assert_eq!(profile.stats[i], expected, "station {i}");
        assert_eq!(profile.places.position[i], place.position, "station {i}: position");
        assert_eq!(
            profile.places.segment[i] as usize, place.segment,
            "station {i}: segment"
        );
    }
    // Nothing but the seven files, their manifest and the folder's lock: no
    // temporary leftovers, no working folder.
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            LOCK_FILE,
            PART_FILE,
            PROFILE_FILE,
            RESULTS_MANIFEST,
            SAMPLES_FILE,
            SEGMENTS_FILE,
            SENSITIVITY_FILE,
            STATIONS_FILE,
            VARIANTS_FILE
        ]
    );
}

#[test]
fn angles_are_sampled_in_radians() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("angles.toml");
    let text = std::fs::read_to_string(crate::common::study_path("validation/case3-static.toml")).unwrap();
    std::fs::write(
        &path,
        text.replace("alpha = 15.0", "alpha = { dist = \"uniform\", min = 10.0, max = 20.0 }"),
    )
    .unwrap();
    let study = grindmc::study::Study::load(&path).expect("valid");
    let input = study
        .inputs
        .iter()
        .position(|i| i.key == "path.alpha")
        .expect("alpha sampled");
    assert_eq!(study.inputs[input].unit, "rad");
    let results = run_cpu(&study, 50, None);
    for s in &results.samples {
        let alpha = s.values[input];
        assert!(
            (10f64.to_radians()..=20f64.to_radians()).contains(&alpha),
            "alpha = {alpha} rad"
        );
    }
}

/// `variants.parquet` is ordered by segment, then variant, says so in
/// every row group's sorting columns, keeps each segment in row groups of
/// its own (so a reader filtering on `segment` skips the others by their
/// statistics), and stores its floats byte-stream-split and the variant
/// index delta-encoded. Read with the `parquet` crate, not grindmc's reader.
/// Both ways of writing it: batches of 1 050 variants (past
/// `MIN_COPIED_ROW_GROUP_ROWS`) are copied as encoded, two row groups per
/// segment; batches of 700 are re-encoded, one row group per segment; the
/// two files hold the same rows, column for column.
#[test]
fn variants_file_is_sorted_by_segment_then_variant_with_row_groups_per_segment() {
    use grindmc::output::variants::MIN_COPIED_ROW_GROUP_ROWS;
    const { assert!(700 < MIN_COPIED_ROW_GROUP_ROWS && MIN_COPIED_ROW_GROUP_ROWS <= 1050) };
    let study = load("bench/basin-mixer-short.toml");
    let dir = tempfile::tempdir().expect("temp dir");
    let mut tables = Vec::new();
    for (batch_size, groups_per_segment) in [(1050, 2), (700, 1)] {
        let out = dir.path().join(format!("batches-of-{batch_size}"));
        run_durable(&study, &CpuEngine::default(), &out, &options(&study, 2100, batch_size)).expect("run");
        check_variants_layout(&out.join(VARIANTS_FILE), study.segments.len(), 2100, groups_per_segment);
        tables.push(crate::common::read_batch(&out.join(VARIANTS_FILE)));
    }
    assert_eq!(tables[0].schema(), tables[1].schema());
    for (name, (a, b)) in tables[0]
        .schema()
        .fields()
        .iter()
        .map(|f| f.name())
        .zip(tables[0].columns().iter().zip(tables[1].columns()))
    {
        assert_eq!(a.to_data(), b.to_data(), "column {name}");
    }
}

/// The layout [`variants_file_is_sorted_by_segment_then_variant_with_row_groups_per_segment`]
/// checks, of a file of `n_variants` variants on `n_seg` segments written
/// in `groups_per_segment` equal row groups per segment.
fn check_variants_layout(path: &std::path::Path, n_seg: usize, n_variants: u64, groups_per_segment: usize) {
    use parquet::basic::Encoding;
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use parquet::file::statistics::Statistics;

    let file = std::fs::File::open(path).expect("variants.parquet");
    let reader = SerializedFileReader::new(file).expect("footer");
    let meta = reader.metadata();
    let schema = meta.file_metadata().schema_descr();
    let index = |name: &str| schema.columns().iter().position(|c| c.name() == name).expect(name);
    let (segment, variant) = (index("segment"), index("variant"));
    assert_eq!(meta.num_row_groups(), n_seg * groups_per_segment, "row groups");
    for (k, rg) in meta.row_groups().iter().enumerate() {
        let sorting = rg.sorting_columns().expect("sorting columns declared");
        let declared: Vec<(i32, bool)> = sorting.iter().map(|c| (c.column_idx, c.descending)).collect();
        assert_eq!(
            declared,
            [(segment as i32, false), (variant as i32, false)],
            "row group {k}"
        );
        let j = (k / groups_per_segment) as i32;
        match rg.column(segment).statistics() {
            Some(Statistics::Int32(s)) => {
                assert_eq!((s.min_opt(), s.max_opt()), (Some(&j), Some(&j)), "row group {k}")
            }
            other => panic!("row group {k}: segment statistics {other:?}"),
        }
        assert_eq!(
            rg.num_rows() as u64,
            n_variants / groups_per_segment as u64,
            "row group {k}: its share of the variants"
        );
        for c in rg.columns() {
            let name = c.column_descr().name();
            let want = match c.column_type() {
                parquet::basic::Type::DOUBLE => Some(Encoding::BYTE_STREAM_SPLIT),
                _ if name == "variant" => Some(Encoding::DELTA_BINARY_PACKED),
                _ => None,
            };
            if let Some(want) = want {
                assert!(
                    c.encodings().any(|e| e == want),
                    "{name}: encodings {:?}, want {want:?}",
                    c.encodings().collect::<Vec<_>>()
                );
            }
        }
    }
    // The rows themselves: segment by segment, each in variant order.
    let batch = crate::common::read_batch(path);
    let v = batch
        .column_by_name("variant")
        .unwrap()
        .as_any()
        .downcast_ref::<UInt64Array>()
        .unwrap();
    let s = batch
        .column_by_name("segment")
        .unwrap()
        .as_any()
        .downcast_ref::<UInt32Array>()
        .unwrap();
    let rows: Vec<(u32, u64)> = (0..batch.num_rows()).map(|r| (s.value(r), v.value(r))).collect();
    let want: Vec<(u32, u64)> = (0..n_seg as u32)
        .flat_map(|j| (0..n_variants).map(move |i| (j, i)))
        .collect();
    assert_eq!(rows, want);
}

/// `merge --keep flagged` and `none` over shards that kept every row write
/// the files a single run with that `--keep` writes, column for column
/// (so the flagged rows and every statistic over all variants).
#[test]
fn merge_keep_writes_what_a_single_run_with_that_keep_writes() {
    use crate::common::{output_text, path_arg, read_batch, run_cli};

    let dir = tempfile::tempdir().expect("temp dir");
    let study = crate::common::study_path("bench/basin-mixer-short.toml");
    let run = |name: &str, extra: &[&str]| run_into(dir.path(), &study, name, "900", "256", extra);
    let shards = [run("shard0", &["--shard", "0/2"]), run("shard1", &["--shard", "1/2"])];
    for keep in ["flagged", "none"] {
        let single = run(&format!("single-{keep}"), &["--keep", keep]);
        let merged = dir.path().join(format!("merged-{keep}"));
        let o = run_cli(&[
            "merge",
            path_arg(&merged),
            path_arg(&shards[1]),
            path_arg(&shards[0]),
            "--keep",
            keep,
        ]);
        assert!(o.status.success(), "merge --keep {keep}: {}", output_text(&o));
        let table = grindmc::output::parquet::read_table(&merged.join(VARIANTS_FILE)).expect("merged variants");
        assert_eq!(table.metadata.get("grindmc.variant_rows"), Some(keep));
        let rows = table.batches.iter().map(|b| b.num_rows()).sum::<usize>();
        let mut files = vec![SEGMENTS_FILE, PART_FILE, SAMPLES_FILE, SENSITIVITY_FILE];
        match keep {
            "flagged" => {
                assert!(rows > 0 && rows < 900 * 9, "{rows} flagged rows");
                files.push(VARIANTS_FILE);
            }
            _ => assert_eq!(rows, 0, "--keep none"),
        }
        for file in files {
            let (got, want) = (read_batch(&merged.join(file)), read_batch(&single.join(file)));
            assert_eq!(got.schema().fields(), want.schema().fields(), "--keep {keep}: {file}");
            assert_eq!(got.columns(), want.columns(), "--keep {keep}: {file}");
        }
    }
}

/// Shards run with `--keep flagged` (or `none`) merge to what a single run
/// with that `--keep` writes: variants.parquet, part.parquet, samples and
/// sensitivity column for column, segments.parquet's and profile.parquet's
/// counts, shares and quantiles bit for bit and their means and standard
/// deviations to rounding (they are combined from the shards' moments).
/// Both studies: the short one, its quantiles computed past a small
/// quantile budget (the streamed path), and the basin mixer with its
/// finished-surface stations, past a small profile budget. The
/// sensitivity comes from the first 400 variants, which span two of the
/// three shards. A merge cannot keep rows the shards did not keep.
#[test]
fn shards_that_keep_flagged_rows_merge_to_the_single_runs_results() {
    use crate::common::{grindmc_cpu, output_text, path_arg, read_batch};

    let dir = tempfile::tempdir().expect("temp dir");
    let cli = |args: &[&str]| {
        grindmc_cpu(args)
            .env("GRINDMC_SENSITIVITY_VARIANTS", "400")
            .env("GRINDMC_QUANTILE_BUDGET", "50")
            .env("GRINDMC_PROFILE_BUDGET", "200")
            .output()
            .expect("run grindmc")
    };
    let studies = [
        ("short", crate::common::study_path("bench/basin-mixer-short.toml")),
        ("surface", crate::common::study_path("basin-mixer.toml")),
    ];
    for (label, study) in &studies {
        let run = |name: &str, extra: &[&str]| {
            let out = dir.path().join(format!("{label}-{name}"));
            let mut args = vec!["run", path_arg(study), "--variants", "900", "--batch-size", "128"];
            args.extend_from_slice(&["--time-step", "1e-3"]);
            args.extend_from_slice(extra);
            args.extend_from_slice(&["--out", path_arg(&out)]);
            let o = cli(&args);
            assert!(o.status.success(), "{name}: {}", output_text(&o));
            out
        };
        for keep in ["flagged", "none"] {
            let single = run(&format!("single-{keep}"), &["--keep", keep]);
            let shards: Vec<_> = (0..3)
                .map(|k| run(&format!("{keep}-{k}"), &["--keep", keep, "--shard", &format!("{k}/3")]))
                .collect();
            let merged = dir.path().join(format!("{label}-merged-{keep}"));
            let o = cli(&[
                "merge",
                path_arg(&merged),
                path_arg(&shards[2]),
                path_arg(&shards[0]),
                path_arg(&shards[1]),
            ]);
            let when = format!("{label}, --keep {keep}");
            assert!(o.status.success(), "merge of {when} shards: {}", output_text(&o));
            let rows = grindmc::output::parquet::read_table(&merged.join(VARIANTS_FILE)).expect("merged variants");
            assert_eq!(rows.metadata.get("grindmc.variant_rows"), Some(keep));
            let mut files = vec![PART_FILE, SAMPLES_FILE, SENSITIVITY_FILE];
            match keep {
                "flagged" => files.push(VARIANTS_FILE),
                _ => assert_eq!(rows.batches.iter().map(|b| b.num_rows()).sum::<usize>(), 0, "{when}"),
            }
            for file in files {
                let (got, want) = (read_batch(&merged.join(file)), read_batch(&single.join(file)));
                assert_eq!(got.schema().fields(), want.schema().fields(), "{when}: {file}");
                assert_eq!(got.columns(), want.columns(), "{when}: {file}");
            }
            let quantiles = assert_same_but_moments_rounding(&merged, &single, SEGMENTS_FILE, &when);
            assert!(
                quantiles >= 7,
                "{when}: the quantile columns were compared ({quantiles})"
            );
            assert_eq!(merged.join(PROFILE_FILE).is_file(), *label == "surface", "{when}");
            if *label == "surface" {
                let quantiles = assert_same_but_moments_rounding(&merged, &single, PROFILE_FILE, &when);
                assert_eq!(quantiles, 3, "{when}: the profile's quantiles");
            }
            // The merged rows are the shards': no more can be kept.
            let more = dir.path().join(format!("{label}-more-{keep}"));
            let all = [&shards[0], &shards[1], &shards[2]].map(|s| path_arg(s));
            let o = cli(&["merge", path_arg(&more), all[0], all[1], all[2], "--keep", "all"]);
            assert_eq!(o.status.code(), Some(2), "{}", output_text(&o));
            assert!(
                output_text(&o).contains("a merge cannot keep every variant's rows"),
                "{}",
                output_text(&o)
            );
        }
    }
}

/// `file` of results `a` and `b` holds the same columns, equal value for
/// value except the means and standard deviations, equal to 1e-12
/// relative; returns how many quantile columns (`…_pNN`) it compared.
fn assert_same_but_moments_rounding(a: &std::path::Path, b: &std::path::Path, file: &str, when: &str) -> usize {
    use crate::common::read_batch;
    let (got, want) = (read_batch(&a.join(file)), read_batch(&b.join(file)));
    assert_eq!(got.schema().fields(), want.schema().fields(), "{when}: {file}");
    let mut quantiles = 0;
    for (k, field) in want.schema().fields().iter().enumerate() {
        let name = field.name().as_str();
        let (g, w) = (got.column(k), want.column(k));
        if !(name.ends_with("_mean") || name.ends_with("_sd")) {
            assert_eq!(g, w, "{when}: {file} {name}");
            quantiles += name
                .rsplit('_')
                .next()
                .is_some_and(|p| p.starts_with('p') && p[1..].parse::<u32>().is_ok()) as usize;
            continue;
        }
        let (g, w) = (
            g.as_any().downcast_ref::<Float64Array>().unwrap(),
            w.as_any().downcast_ref::<Float64Array>().unwrap(),
        );
        for r in 0..w.len() {
            assert_eq!(g.is_null(r), w.is_null(r), "{when}: {file} {name} row {r}");
            if !w.is_null(r) {
                let (x, y) = (g.value(r), w.value(r));
                assert!(
                    (x - y).abs() <= 1e-12 * y.abs().max(1e-300),
                    "{when}: {file} {name} row {r}: merged {x} vs single {y}"
                );
            }
        }
    }
    quantiles
}

/// `run --keep`: flagged keeps exactly the rows of the variants that lost
/// contact on a contact segment, left a force window or failed (all their
/// segments), none keeps no rows; the statistics, the part, the samples and
/// the sensitivity are those of `--keep all` value for value. The flagged
/// set is derived here from the `--keep all` rows and the limits in
/// segments.parquet. `merge` refuses a whole run that kept only flagged
/// rows (no shard, so no summary for a merge), and a finished run is not
/// taken for one with another `--keep`.
#[test]
fn keep_flagged_and_none_write_fewer_rows_and_the_same_statistics() {
    use crate::common::{output_text, path_arg, read_batch, run_cli};
    use std::collections::BTreeSet;

    let dir = tempfile::tempdir().expect("temp dir");
    let study = crate::common::study_path("bench/basin-mixer-short.toml");
    let run = |keep: &str| {
        let out = dir.path().join(keep);
        let o = run_cli(&[
            "run",
            path_arg(&study),
            "--variants",
            "900",
            "--batch-size",
            "256",
            "--keep",
            keep,
            "--out",
            path_arg(&out),
        ]);
        assert!(o.status.success(), "--keep {keep}: {}", output_text(&o));
        out
    };
    let (all, flagged, none) = (run("all"), run("flagged"), run("none"));
    for file in [SEGMENTS_FILE, PART_FILE, SAMPLES_FILE, SENSITIVITY_FILE] {
        let want = read_batch(&all.join(file));
        for other in [&flagged, &none] {
            let got = read_batch(&other.join(file));
            assert_eq!(got.columns(), want.columns(), "{file} of {}", other.display());
        }
    }
    // The flagged variants, from every row and the limits.
    let rows = read_batch(&all.join(VARIANTS_FILE));
    let segments = read_batch(&all.join(SEGMENTS_FILE));
    let expect = segments
        .column_by_name("expect_contact")
        .unwrap()
        .as_any()
        .downcast_ref::<BooleanArray>()
        .unwrap();
    let (max_limit, min_limit) = (
        f64_column(&segments, "fn_max_limit"),
        f64_column(&segments, "fn_min_limit"),
    );
    let limit = |c: &Float64Array, j: usize| (!c.is_null(j)).then(|| c.value(j));
    let variant = rows
        .column_by_name("variant")
        .unwrap()
        .as_any()
        .downcast_ref::<UInt64Array>()
        .unwrap();
    let segment = rows
        .column_by_name("segment")
        .unwrap()
        .as_any()
        .downcast_ref::<UInt32Array>()
        .unwrap();
    let failed = rows
        .column_by_name("failed")
        .unwrap()
        .as_any()
        .downcast_ref::<BooleanArray>()
        .unwrap();
    let lost = rows
        .column_by_name("lost")
        .unwrap()
        .as_any()
        .downcast_ref::<BooleanArray>()
        .unwrap();
    let (fn_min, fn_max) = (f64_column(&rows, "fn_min"), f64_column(&rows, "fn_max"));
    let mut want: BTreeSet<u64> = BTreeSet::new();
    let (mut by_loss, mut by_window) = (0, 0);
    for r in 0..rows.num_rows() {
        let j = segment.value(r) as usize;
        let loss = !failed.value(r) && expect.value(j) && lost.value(r);
        let window = !failed.value(r)
            && (limit(max_limit, j).is_some_and(|l| fn_max.value(r) > l)
                || limit(min_limit, j).is_some_and(|l| fn_min.value(r) < l));
        by_loss += loss as usize;
        by_window += window as usize;
        if failed.value(r) || loss || window {
            want.insert(variant.value(r));
        }
    }
    assert!(
        by_loss > 0 && by_window > 0,
        "the case flags by loss ({by_loss}) and by window ({by_window})"
    );
    assert!(want.len() < 900, "some variants are not flagged");
    let kept = read_batch(&flagged.join(VARIANTS_FILE));
    let kept_variant = kept
        .column_by_name("variant")
        .unwrap()
        .as_any()
        .downcast_ref::<UInt64Array>()
        .unwrap();
    let got: BTreeSet<u64> = kept_variant.values().iter().copied().collect();
    assert_eq!(got, want, "the flagged variants");
    assert_eq!(
        kept.num_rows(),
        want.len() * segments.num_rows(),
        "every segment of each"
    );
    // The kept rows are the --keep all rows of those variants, in the file's order.
    let mask: BooleanArray = variant.values().iter().map(|v| Some(want.contains(v))).collect();
    let expected = arrow_select::filter::filter_record_batch(&rows, &mask).unwrap();
    assert_eq!(kept.columns(), expected.columns());
    let nothing =
        grindmc::output::parquet::read_table(&none.join(VARIANTS_FILE)).expect("variants.parquet of --keep none");
    assert_eq!(nothing.batches.iter().map(|b| b.num_rows()).sum::<usize>(), 0);
    assert_eq!(nothing.schema.fields().len(), rows.num_columns(), "the schema stays");
    assert_eq!(nothing.metadata.get("grindmc.variant_rows"), Some("none"));

    // A whole run that kept only flagged rows left no summary to merge from.
    let merged = dir.path().join("merged");
    let o = run_cli(&["merge", path_arg(&merged), path_arg(&flagged)]);
    assert!(!o.status.success());
    assert!(
        output_text(&o).contains("only the flagged variants' rows (--keep flagged)"),
        "{}",
        output_text(&o)
    );
    // The same run with another --keep is another run's results.
    let o = run_cli(&[
        "run",
        path_arg(&study),
        "--variants",
        "900",
        "--keep",
        "all",
        "--out",
        path_arg(&flagged),
    ]);
    assert_eq!(o.status.code(), Some(5), "{}", output_text(&o));
    assert!(
        output_text(&o).contains("--keep flagged (there) vs all (now)"),
        "{}",
        output_text(&o)
    );
}

/// `grindmc run STUDY --variants VARIANTS --batch-size BATCH EXTRA` into
/// `dir/name`, which it returns; the run must succeed.
fn run_into(
    dir: &std::path::Path,
    study: &std::path::Path,
    name: &str,
    variants: &str,
    batch: &str,
    extra: &[&str],
) -> std::path::PathBuf {
    use crate::common::{output_text, path_arg, run_cli};
    let out = dir.join(name);
    let mut args = vec!["run", path_arg(study), "--variants", variants, "--batch-size", batch];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", path_arg(&out)]);
    let o = run_cli(&args);
    assert!(o.status.success(), "{name}: {}", output_text(&o));
    out
}

/// The basin mixer with Kp and v_belt sampled, written to `dir`.
fn sampled_preston_study(dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("sampled-preston.toml");
    let text = std::fs::read_to_string(crate::common::study_path("basin-mixer.toml")).unwrap();
    let text = text
        .replace(
            "belt_speed = 30.0",
            "belt_speed = { dist = \"uniform\", min = 25.0, max = 35.0 }",
        )
        .replace(
            "preston = 1.0e-11",
            "preston = { dist = \"uniform\", min = 0.5e-11, max = 1.5e-11 }",
        );
    std::fs::write(&path, text).unwrap();
    path
}

/// A merge derives `removal` as a run does: from the shards' samples files
/// where the Preston rate is sampled, with the machine of the study the
/// shards embed. The merged statistics equal a single run's.
#[test]
fn merged_shards_derive_a_sampled_removal_as_a_single_run_does() {
    use crate::common::{output_text, path_arg, read_batch, run_cli};

    let dir = tempfile::tempdir().expect("temp dir");
    let study = sampled_preston_study(dir.path());
    let run = |name: &str, extra: &[&str]| run_into(dir.path(), &study, name, "40", "16", extra);
    let single = run("single", &[]);
    let shards = [run("shard0", &["--shard", "0/2"]), run("shard1", &["--shard", "1/2"])];
    let merged = dir.path().join("merged");
    let o = run_cli(&["merge", path_arg(&merged), path_arg(&shards[0]), path_arg(&shards[1])]);
    assert!(o.status.success(), "merge: {}", output_text(&o));
    let (got, want) = (
        read_batch(&merged.join(SEGMENTS_FILE)),
        read_batch(&single.join(SEGMENTS_FILE)),
    );
    let removal = f64_column(&want, "removal_mean");
    assert_eq!(removal.null_count(), 0, "removal_mean on every segment");
    for name in ["removal_mean", "removal_sd", "fn_mean_mean", "fn_mean_sd"] {
        assert_eq!(f64_column(&got, name), f64_column(&want, name), "{name}");
    }
}

/// `removal` is not stored: the statistics derive it from `impulse` and
/// each variant's Preston rate. With Kp and v_belt both sampled, the rate
/// comes from the samples files, read beside the rows of three batch
/// files; the statistics equal the in-memory run's (which has the
/// engine's `removal`) bit for bit, so a rate taken from another variant,
/// or a fixed rate, fails here.
#[test]
fn removal_statistics_with_a_sampled_preston_rate_equal_the_engines() {
    let dir = tempfile::tempdir().expect("temp dir");
    let study = grindmc::study::Study::load(&sampled_preston_study(dir.path())).expect("valid");
    let sampled = |key: &str| study.inputs.iter().any(|i| i.key == key);
    assert!(sampled("machine.preston") && sampled("machine.belt_speed"));
    let results = run_cpu(&study, 12, None);
    let out = dir.path().join("out");
    run_durable(&study, &CpuEngine::default(), &out, &options(&study, 12, 5)).expect("write");
    let segments = read_table(&out.join(SEGMENTS_FILE)).expect("read segments");
    let batch = &segments.batches[0];
    for (j, s) in results.stats.iter().enumerate() {
        for (name, want) in [
            ("removal_mean", s.removal_mean),
            ("removal_sd", s.removal_sd),
            ("fn_mean_mean", s.fn_mean_mean),
            ("fn_mean_sd", s.fn_mean_sd),
        ] {
            assert!(want.is_some(), "segment {j}: {name}");
            assert_eq!(Some(f64_column(batch, name).value(j)), want, "segment {j}: {name}");
        }
    }
}
