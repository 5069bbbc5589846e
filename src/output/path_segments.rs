//! What the results tables need of a path besides its variants: each
//! segment's name, contact flag, force window, targets and integrated
//! duration ([`PathSegments`]; a merge has no study file and reads them back
//! from `segments.parquet`), and the shares a target can bound
//! ([`TARGETED_SHARES`]) with their verdicts.

use crate::stats::verdict::{judge, Verdict};
use crate::stats::{ForceWindow, SegmentRule, SegmentStats, SurfaceBand};
use crate::study::{casting_node_of, SegmentTargets, Study};

/// A share of `segments.parquet` that a target can bound: its column, the
/// target in [`SegmentTargets`] and the share with its interval in
/// [`SegmentStats`]. Each gets a `target_<share>` and a `verdict_<share>`
/// column after the statistics.
pub(crate) struct TargetedShare {
    pub share: &'static str,
    pub target: fn(&SegmentTargets) -> Option<f64>,
    pub set_target: fn(&mut SegmentTargets, Option<f64>),
    /// The share, its interval's lower and upper end.
    pub value: fn(&SegmentStats) -> [Option<f64>; 3],
}

pub(crate) const TARGETED_SHARES: [TargetedShare; 3] = [
    TargetedShare {
        share: "p_loss",
        target: |t| t.p_loss,
        set_target: |t, v| t.p_loss = v,
        value: |s| [s.p_loss, s.p_loss_lo, s.p_loss_hi],
    },
    TargetedShare {
        share: "p_over",
        target: |t| t.p_over,
        set_target: |t, v| t.p_over = v,
        value: |s| [s.p_over, s.p_over_lo, s.p_over_hi],
    },
    TargetedShare {
        share: "p_under",
        target: |t| t.p_under,
        set_target: |t, v| t.p_under = v,
        value: |s| [s.p_under, s.p_under_lo, s.p_under_hi],
    },
];

impl TargetedShare {
    /// The verdict on this share of `stats` against the segment's target.
    pub fn verdict(&self, targets: &SegmentTargets, stats: &SegmentStats) -> Option<Verdict> {
        let [_, lo, hi] = (self.value)(stats);
        judge(lo, hi, (self.target)(targets))
    }
}

/// A share of the part that a target can bound: its name, the share with
/// its interval's ends, and the target.
pub type PartShare = (&'static str, [Option<f64>; 3], Option<f64>);

/// Where each casting node of a path sits (node k at index k), from
/// [`PathSegments::node_locations`].
#[derive(Clone, Debug, PartialEq)]
pub struct NodeLocations(Vec<String>);

impl NodeLocations {
    /// Where a sampled input acts, for a casting node (`None` for every
    /// other input): `between 'entry' and 'tip', t = 0.350 s`.
    pub fn of(&self, input: &str) -> Option<&str> {
        self.0.get(casting_node_of(input)?).map(String::as_str)
    }
}

/// Names, `expect_contact` and force limits of a path's segments: all that
/// the segment and part tables need besides the variants (a merge has no
/// study file).
#[derive(Clone, Debug, PartialEq)]
pub struct PathSegments {
    pub names: Vec<String>,
    pub expect_contact: Vec<bool>,
    /// `fn_max_limit` per segment, N.
    pub fn_max_limit: Vec<Option<f64>>,
    /// `fn_min_limit` per segment, N.
    pub fn_min_limit: Vec<Option<f64>>,
    /// The finished surface's band per segment, m (docs/model.md §16):
    /// on the contact segments with stations of a study with `[surface]`.
    pub band: Vec<Option<SurfaceBand>>,
    /// The targets of every segment.
    pub targets: Vec<SegmentTargets>,
    /// Every segment's duration as integrated (steps · Δt), s.
    pub durations: Vec<f64>,
    /// The target of the part's scrap share (`part.parquet`).
    pub part_scrap_target: Option<f64>,
    /// The target of the part's share out of the finished surface's band.
    pub part_band_target: Option<f64>,
}

impl PathSegments {
    pub fn of(study: &Study) -> Self {
        PathSegments {
            names: study.segments.iter().map(|s| s.name.clone()).collect(),
            expect_contact: study.segments.iter().map(|s| s.expect_contact).collect(),
            fn_max_limit: study.segments.iter().map(|s| s.fn_max_limit).collect(),
            fn_min_limit: study.segments.iter().map(|s| s.fn_min_limit).collect(),
            band: Self::bands_of(study),
            targets: study.segments.iter().map(|s| s.targets).collect(),
            part_scrap_target: study.part_scrap_target,
            part_band_target: study.part_band_target,
            durations: study
                .segments
                .iter()
                .map(|s| s.steps as f64 * study.solver.time_step)
                .collect(),
        }
    }

    /// Each segment's band: where `[surface]` judges its stations.
    fn bands_of(study: &Study) -> Vec<Option<SurfaceBand>> {
        study
            .segments
            .iter()
            .enumerate()
            .map(|(j, s)| {
                let spec = study.surface.as_ref()?;
                (s.expect_contact && spec.lengths[j] > 0.0).then_some(SurfaceBand {
                    min: -spec.tolerance_below,
                    max: spec.tolerance_above,
                })
            })
            .collect()
    }

    /// Segment `j`'s force window.
    pub fn window(&self, j: usize) -> ForceWindow {
        ForceWindow {
            min: self.fn_min_limit[j],
            max: self.fn_max_limit[j],
        }
    }

    /// Every segment's force window, in path order.
    pub fn windows(&self) -> Vec<ForceWindow> {
        (0..self.names.len()).map(|j| self.window(j)).collect()
    }

    /// Where each casting node sits on the path, in one pass over the
    /// segments: the segments it bounds and its time from the path's start.
    pub fn node_locations(&self) -> NodeLocations {
        let last = self.names.len();
        let mut t = 0.0;
        let places = (0..=last)
            .filter(|_| last > 0)
            .map(|k| {
                let place = match k {
                    0 => format!("start of '{}' (the path's start)", self.names[0]),
                    k if k == last => format!("end of '{}' (the path's end)", self.names[last - 1]),
                    k => format!("between '{}' and '{}'", self.names[k - 1], self.names[k]),
                };
                let text = format!("{place}, t = {t:.3} s");
                t += self.durations.get(k).copied().unwrap_or(0.0);
                text
            })
            .collect();
        NodeLocations(places)
    }

    /// An input's name for a chart's narrow label column: a casting node
    /// by its index and the segments it bounds (`node[8] tip/outer-arc-1`),
    /// every other input by its key.
    pub fn input_label(&self, input: &str) -> String {
        let Some(k) = casting_node_of(input) else {
            return input.to_string();
        };
        let name = |j: usize| self.names.get(j).map(String::as_str);
        match (k.checked_sub(1).and_then(name), name(k)) {
            (Some(before), Some(after)) => format!("node[{k}] {before}/{after}"),
            (None, Some(first)) => format!("node[{k}] start/{first}"),
            (Some(last), None) => format!("node[{k}] {last}/end"),
            (None, None) => input.to_string(),
        }
    }

    /// The part's targeted shares: name, the share with its interval, and
    /// the study's target for it (`p_scrap`, `p_part_band`).
    pub fn part_shares(&self, part: &crate::stats::PartStats) -> [PartShare; 2] {
        [
            (
                "p_scrap",
                [part.p_scrap, part.p_scrap_lo, part.p_scrap_hi],
                self.part_scrap_target,
            ),
            (
                "p_part_band",
                [part.p_part_band, part.p_part_band_lo, part.p_part_band_hi],
                self.part_band_target,
            ),
        ]
    }

    /// What judging a part needs of every segment, in path order.
    pub fn part_rules(&self) -> Vec<SegmentRule> {
        (0..self.names.len())
            .map(|j| SegmentRule {
                expect_contact: self.expect_contact[j],
                window: self.window(j),
                band: self.band[j],
            })
            .collect()
    }
}
