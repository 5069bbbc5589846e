//! The Parquet column reference (`docs/columns.md`), generated from the
//! tables' own schemas: every column's name, type, unit and description as
//! the files carry them in their field metadata. `tests/docs.rs` fails when
//! the committed page is not what this produces.

use arrow_schema::{DataType, SchemaRef};

use super::description::{RESULTS_REVISION, RESULTS_SCHEMA_VERSION};
use super::files::{
    BELT_LIFE_FILE, COMPARE_FILE, DESIGN_POINTS_FILE, ESTIMATES_FILE, FORCE_TAILS_FILE, PART_FILE, PROFILE_FILE,
    SAMPLES_FILE, SEGMENTS_FILE, SENSITIVITY_FILE, STATIONS_FILE, SWEEP_FILE, TUNE_CURVES_FILE, TUNE_FILE,
    VARIANTS_FILE,
};

/// One table of the reference: its file, what a row is, and its columns.
struct TableReference {
    file: &'static str,
    row: &'static str,
    schema: SchemaRef,
}

fn tables() -> Vec<TableReference> {
    vec![
        TableReference {
            file: SEGMENTS_FILE,
            row: "One row per path segment",
            schema: super::segments::segments_schema(),
        },
        TableReference {
            file: PART_FILE,
            row: "One row: the part (a variant is one part)",
            schema: super::part::part_schema(),
        },
        TableReference {
            file: VARIANTS_FILE,
            row: "One row per variant and segment, sorted by segment then variant",
            schema: super::variants::variants_schema(),
        },
        TableReference {
            file: SAMPLES_FILE,
            row: "One row per variant; after `variant`, one column per sampled input, named by its study key \
                  (here `machine.mu`, for example)",
            schema: super::samples::example_schema("machine.mu", "1"),
        },
        TableReference {
            file: SENSITIVITY_FILE,
            row: "One row per segment (or the part), input and outcome",
            schema: super::sensitivity::sensitivity_schema(),
        },
        TableReference {
            file: PROFILE_FILE,
            row: "One row per station along the path: the finished surface (a study with `[surface]`)",
            schema: super::profile::profile_schema(),
        },
        TableReference {
            file: BELT_LIFE_FILE,
            row: "One row per stage of the belt's life, segment (or the part) and share (`grindmc run --belt-life`)",
            schema: super::belt_life::belt_life_schema(),
        },
        TableReference {
            file: STATIONS_FILE,
            row: "One row per variant: its finished-surface error at every station, one column `station_NNNNN` \
                  per row of profile.parquet (here two stations; `[surface]` and `--keep all`)",
            schema: super::profile::stations_schema(2),
        },
        TableReference {
            file: SWEEP_FILE,
            row: "One row per grid point and segment (`grindmc sweep`); after `point`, one column per swept \
                  parameter, named by its key (here `path.wheel_speed`)",
            schema: super::sweep::sweep_schema(&["path.wheel_speed".to_string()]),
        },
        TableReference {
            file: TUNE_FILE,
            row: "One row per segment (`grindmc tune`)",
            schema: super::tune::tune_schema(),
        },
        TableReference {
            file: TUNE_CURVES_FILE,
            row: "One row per candidate `grindmc tune` evaluated",
            schema: super::tune::curve_schema(),
        },
        TableReference {
            file: ESTIMATES_FILE,
            row: "One row per share of a rare-event run (`--estimator importance` or `subset`): each segment's \
                  p_loss, p_over and p_under, then the part's",
            schema: super::estimates::estimates_schema(),
        },
        TableReference {
            file: DESIGN_POINTS_FILE,
            row: "One row per failure region and input of a rare-event run: the design point",
            schema: super::estimates::design_points_schema(),
        },
        TableReference {
            file: FORCE_TAILS_FILE,
            row: "One row per segment and far-tail quantile of its force of an importance-sampled run \
                  (`--estimator importance`; no rows after subset simulation): fn_max of the segments with an \
                  fn_max_limit, fn_min of those with an fn_min_limit",
            schema: super::estimates::force_tails_schema(),
        },
        TableReference {
            file: COMPARE_FILE,
            row: "One row per compared statistic (`grindmc compare`)",
            schema: super::compare::compare_schema(),
        },
        TableReference {
            file: "trace-LABEL.parquet",
            row: "One row per recorded step of one variant (`grindmc trace`)",
            schema: super::trace::trace_schema(),
        },
    ]
}

/// A column's type as a reader sees it.
fn type_name(data_type: &DataType) -> String {
    match data_type {
        DataType::Float64 => "f64".into(),
        DataType::UInt64 => "u64".into(),
        DataType::UInt32 => "u32".into(),
        DataType::Boolean => "bool".into(),
        DataType::Utf8 => "string".into(),
        other => other.to_string(),
    }
}

/// A table cell: `|` escaped.
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

/// `docs/columns.md` as the code defines it.
pub fn columns_markdown() -> String {
    let mut out = String::from(
        "# Parquet column reference\n\n\
         Generated from the schemas in `src/output/` (each table's module owns its columns); \
         `tests/docs.rs` fails when this page is stale, and `GRINDMC_BLESS_DOCS=1 cargo test docs` \
         rewrites it. Units and descriptions are also in every file's field metadata \
         (`unit`, `description`). What the files mean, and how to read them, is in \
         [output.md](output.md).\n",
    );
    out.push_str(&format!(
        "\nFiles written by this grindmc carry `grindmc.schema_version` = {RESULTS_SCHEMA_VERSION} \
         (the layout) and `grindmc.results_revision` = {RESULTS_REVISION} (the numbers).\n"
    ));
    for table in tables() {
        out.push_str(&format!("\n## `{}`\n\n{}.\n\n", table.file, table.row));
        out.push_str("| column | type | null | unit | description |\n| --- | --- | --- | --- | --- |\n");
        for field in table.schema.fields() {
            let meta = field.metadata();
            let unit = meta.get("unit").map_or("", String::as_str);
            let doc = meta.get("description").map_or("", String::as_str);
            out.push_str(&format!(
                "| `{}` | {} | {} | {} | {} |\n",
                cell(field.name()),
                type_name(field.data_type()),
                if field.is_nullable() { "yes" } else { "no" },
                cell(unit),
                cell(doc)
            ));
        }
    }
    out
}
