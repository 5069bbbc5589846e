//! Parquet write → read round trip: schemas, units, metadata and values.

use arrow_array::{Array, BooleanArray, Float64Array, StringArray, UInt32Array, UInt64Array};
use grindmc::app::{run_durable, ProgressMode, RunOptions};
use grindmc::engine::cpu::CpuEngine;
use grindmc::output::parquet::{read_table, SAMPLES_FILE, SEGMENTS_FILE, VARIANTS_FILE};
use grindmc::study::Design;

use crate::common::{load, run_cpu};

fn f64_column<'a>(batch: &'a arrow_array::RecordBatch, name: &str) -> &'a Float64Array {
    batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("column {name}"))
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap_or_else(|| panic!("{name} is Float64"))
}

#[test]
fn results_round_trip_through_parquet() {
    let study = load("basin-mixer.toml");
    let results = run_cpu(&study, 12, None);
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    // The files `grindmc run` writes, compared with the in-memory run of the same seed.
    let opts = RunOptions {
        seed: study.seed,
        variants: 12,
        shard: grindmc::output::description::Shard::WHOLE,
        batch_size: 5,
        target_ci: None,
        design: Design::Mc,
        force: false,
        progress: ProgressMode::Hidden,
    };
    run_durable(&study, &CpuEngine::default(), &out, &opts).expect("write");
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
    for (j, seg) in study.segments.iter().enumerate() {
        assert_eq!(names.value(j), seg.name);
        let s = &results.stats[j];
        assert_eq!(f64_column(batch, "p_loss").value(j), s.p_loss.unwrap());
        assert_eq!(f64_column(batch, "fn_min_p01").value(j), s.fn_min_p01.unwrap());
        assert_eq!(f64_column(batch, "removal_sd").value(j), s.removal_sd.unwrap());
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
    let first_loss = f64_column(batch, "first_loss");
    for row in 0..batch.num_rows() {
        let o = &results.outcomes[variant.value(row) as usize];
        let m = o.segments[segment.value(row) as usize];
        assert_eq!(lost.value(row), m.lost);
        assert_eq!(f64_column(batch, "fn_rms").value(row), m.fn_rms);
        assert_eq!(f64_column(batch, "impulse").value(row), m.impulse);
        assert_eq!(first_loss.is_null(row), m.first_loss.is_none());
    }

    let samples = read_table(&out.join(SAMPLES_FILE)).expect("read samples");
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
    // Nothing but the three files: no temporary leftovers.
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names, [SAMPLES_FILE, SEGMENTS_FILE, VARIANTS_FILE]);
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
