//! The part (docs/model.md §10): a variant is one part, and a part is scrap
//! when it loses contact on any contact segment, is pressed above the limit
//! on any segment with an upper force limit, stays below the lower limit
//! on any segment with one, or has its finished surface out of the band
//! anywhere on a contact segment (docs/model.md §16). Failed variants are
//! counted and left out, as for the segments.

use super::{share, ForceWindow, SurfaceBand};
use crate::model::SegmentMetrics;

/// What judging a part needs of one segment.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegmentRule {
    /// Contact loss counts only on segments that expect contact.
    pub expect_contact: bool,
    pub window: ForceWindow,
    /// The finished surface's band on this segment's stations, if judged.
    pub band: Option<SurfaceBand>,
}

impl SegmentRule {
    /// True when a variant's metrics on this segment make it a flagged
    /// variant (`--keep flagged`): a scrap defect here (contact loss where
    /// contact is expected, over- or under-force), or a failure (`None`).
    pub fn flags(&self, metrics: Option<&SegmentMetrics>) -> bool {
        metrics.is_none_or(|m| {
            let mut defects = Defects::default();
            defects.add(self, m);
            defects.scrap()
        })
    }
}

/// The part's shares with their Wilson 95 % intervals; a share is `None`
/// where no segment can produce it (no contact segment, no upper or no
/// lower limit) or no variant succeeded.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PartStats {
    pub n_variants: u64,
    pub n_failed: u64,
    /// Contact lost on any `expect_contact` segment.
    pub p_part_loss: Option<f64>,
    pub p_part_loss_lo: Option<f64>,
    pub p_part_loss_hi: Option<f64>,
    /// `fn_max` above `fn_max_limit` on any segment that has one.
    pub p_part_over: Option<f64>,
    pub p_part_over_lo: Option<f64>,
    pub p_part_over_hi: Option<f64>,
    /// `fn_min` below `fn_min_limit` on any segment that has one.
    pub p_part_under: Option<f64>,
    pub p_part_under_lo: Option<f64>,
    pub p_part_under_hi: Option<f64>,
    /// The finished surface out of the band on any segment that judges it.
    pub p_part_band: Option<f64>,
    pub p_part_band_lo: Option<f64>,
    pub p_part_band_hi: Option<f64>,
    /// Any of the four.
    pub p_scrap: Option<f64>,
    pub p_scrap_lo: Option<f64>,
    pub p_scrap_hi: Option<f64>,
}

/// Which of the three ways to scrap one part took.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Defects {
    pub loss: bool,
    pub over: bool,
    pub under: bool,
    pub band: bool,
}

impl Defects {
    /// The defects of one part from its metrics on every segment.
    pub(crate) fn of(rules: &[SegmentRule], metrics: &[SegmentMetrics]) -> Defects {
        let mut defects = Defects::default();
        for (rule, m) in rules.iter().zip(metrics) {
            defects.add(rule, m);
        }
        defects
    }

    fn add(&mut self, rule: &SegmentRule, m: &SegmentMetrics) {
        self.loss |= rule.expect_contact && m.lost;
        self.over |= rule.window.over(m.fn_max);
        self.under |= rule.window.under(m.fn_min);
        self.band |= rule.band.is_some_and(|b| b.outside(m));
    }

    pub(crate) fn scrap(&self) -> bool {
        self.loss || self.over || self.under || self.band
    }
}

/// The variant whose rows are being read: its index, the segments seen so
/// far, and whether it failed.
#[derive(Clone, Copy, Debug)]
struct Open {
    variant: u64,
    seen: usize,
    failed: bool,
    defects: Defects,
}

/// What [`PartColumns`] counted, as a shard keeps it for a merge without its rows.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PartCounts {
    pub n_variants: u64,
    pub n_failed: u64,
    pub loss: u64,
    pub over: u64,
    pub under: u64,
    pub band: u64,
    pub scrap: u64,
}

/// Counts parts, one variant at a time (whole, or row by row in the order
/// of `variants.parquet`: by variant, then segment).
#[derive(Clone, Debug)]
pub struct PartColumns {
    rules: Vec<SegmentRule>,
    n_variants: u64,
    n_failed: u64,
    loss: u64,
    over: u64,
    under: u64,
    band: u64,
    scrap: u64,
    open: Option<Open>,
}

impl PartColumns {
    pub fn new(rules: Vec<SegmentRule>) -> Self {
        PartColumns {
            rules,
            n_variants: 0,
            n_failed: 0,
            loss: 0,
            over: 0,
            under: 0,
            band: 0,
            scrap: 0,
            open: None,
        }
    }

    /// Adds one variant: its metrics on every segment, `None` if it failed.
    pub fn push_variant(&mut self, metrics: Option<&[SegmentMetrics]>) {
        self.n_variants += 1;
        let Some(metrics) = metrics else {
            self.n_failed += 1;
            return;
        };
        self.count(Defects::of(&self.rules, metrics));
    }

    fn count(&mut self, d: Defects) {
        self.loss += d.loss as u64;
        self.over += d.over as u64;
        self.under += d.under as u64;
        self.band += d.band as u64;
        self.scrap += d.scrap() as u64;
    }

    /// Adds one row of `variants.parquet`: variant `variant` on segment
    /// `segment`, `None` if the variant failed. Rows must come by variant
    /// (ascending), each variant's segments in path order.
    pub fn push_row(&mut self, variant: u64, segment: usize, metrics: Option<&SegmentMetrics>) -> Result<(), String> {
        let n_seg = self.rules.len();
        let open = match self.open.take() {
            Some(open) if open.variant == variant && open.seen == segment => open,
            Some(open) if segment == 0 && variant > open.variant && open.seen == n_seg => {
                self.close(open);
                Open::new(variant)
            }
            None if segment == 0 => Open::new(variant),
            previous => {
                return Err(format!(
                    "rows are not in variant and segment order: variant {variant} segment {segment} after {}",
                    previous.map_or("the start".to_string(), |p| format!(
                        "variant {} with {} of {n_seg} segments",
                        p.variant, p.seen
                    ))
                ))
            }
        };
        let mut open = open;
        match metrics {
            None => open.failed = true,
            Some(m) => {
                let rule = self
                    .rules
                    .get(segment)
                    .ok_or_else(|| format!("segment {segment} of a path of {n_seg} segments"))?;
                open.defects.add(rule, m);
            }
        }
        open.seen += 1;
        self.open = Some(open);
        Ok(())
    }

    /// Scrap parts and parts that did not fail, over the rows so far (a
    /// complete last variant included): what a look during a run judges.
    pub fn scrap_count(&self) -> (u64, u64) {
        let (mut k, mut n) = (self.scrap, self.n_variants - self.n_failed);
        if let Some(o) = self.open.filter(|o| o.seen == self.rules.len() && !o.failed) {
            k += o.defects.scrap() as u64;
            n += 1;
        }
        (k, n)
    }

    /// Parts out of the finished surface's band and parts that did not
    /// fail, over the rows so far, as [`Self::scrap_count`].
    pub fn band_count(&self) -> (u64, u64) {
        let (mut k, mut n) = (self.band, self.n_variants - self.n_failed);
        if let Some(o) = self.open.filter(|o| o.seen == self.rules.len() && !o.failed) {
            k += o.defects.band as u64;
            n += 1;
        }
        (k, n)
    }

    fn close(&mut self, open: Open) {
        self.n_variants += 1;
        if open.failed {
            self.n_failed += 1;
        } else {
            self.count(open.defects);
        }
    }

    /// Counts the last variant; an error if its rows were incomplete.
    fn close_last(&mut self) -> Result<(), String> {
        if let Some(open) = self.open.take() {
            if open.seen != self.rules.len() {
                return Err(format!(
                    "variant {} has {} of {} segment rows",
                    open.variant,
                    open.seen,
                    self.rules.len()
                ));
            }
            self.close(open);
        }
        Ok(())
    }

    /// The counts of `self` and of `later`, which read the rows after
    /// `self`'s (another batch or shard file, counted in parallel).
    pub fn combine(mut self, later: PartColumns) -> Result<PartColumns, String> {
        self.close_last()?;
        self.add(later.counts()?);
        Ok(self)
    }

    /// Adds another stretch's (or shard's) counts to these.
    fn add(&mut self, c: PartCounts) {
        self.n_variants += c.n_variants;
        self.n_failed += c.n_failed;
        self.loss += c.loss;
        self.over += c.over;
        self.under += c.under;
        self.band += c.band;
        self.scrap += c.scrap;
    }

    /// The counts after the last row, for a merge without the rows; an
    /// error if the last variant's rows were incomplete.
    pub fn counts(mut self) -> Result<PartCounts, String> {
        self.close_last()?;
        Ok(PartCounts {
            n_variants: self.n_variants,
            n_failed: self.n_failed,
            loss: self.loss,
            over: self.over,
            under: self.under,
            band: self.band,
            scrap: self.scrap,
        })
    }

    /// The part's statistics from the counts of shards, judged by `rules`.
    pub fn of_counts(rules: Vec<SegmentRule>, shards: &[PartCounts]) -> Result<PartStats, String> {
        let mut columns = PartColumns::new(rules);
        for c in shards {
            let parts = [c.loss, c.over, c.under, c.band, c.scrap];
            let n_ok = c.n_variants.checked_sub(c.n_failed);
            if n_ok.is_none_or(|n| parts.iter().any(|&k| k > n)) {
                return Err(format!("a shard's part counts are inconsistent: {c:?}"));
            }
            columns.add(*c);
        }
        Ok(columns.shares())
    }

    /// The part's statistics after the last row; an error if the last
    /// variant's rows were incomplete.
    pub fn statistics(mut self) -> Result<PartStats, String> {
        self.close_last()?;
        Ok(self.shares())
    }

    /// The part's statistics over whole variants added by [`Self::push_variant`].
    pub fn of_variants<'a>(
        rules: Vec<SegmentRule>,
        variants: impl IntoIterator<Item = Option<&'a [SegmentMetrics]>>,
    ) -> PartStats {
        let mut columns = PartColumns::new(rules);
        variants.into_iter().for_each(|v| columns.push_variant(v));
        columns.shares()
    }

    fn shares(&self) -> PartStats {
        let n_ok = self.n_variants - self.n_failed;
        let has_contact = self.rules.iter().any(|r| r.expect_contact);
        let has_max = self.rules.iter().any(|r| r.window.max.is_some());
        let has_min = self.rules.iter().any(|r| r.window.min.is_some());
        let when = |applies: bool, k: u64| if applies { share(k, n_ok) } else { (None, None, None) };
        let loss = when(has_contact, self.loss);
        let over = when(has_max, self.over);
        let under = when(has_min, self.under);
        let has_band = self.rules.iter().any(|r| r.band.is_some());
        let band = when(has_band, self.band);
        let scrap = when(has_contact || has_max || has_min || has_band, self.scrap);
        PartStats {
            n_variants: self.n_variants,
            n_failed: self.n_failed,
            p_part_loss: loss.0,
            p_part_loss_lo: loss.1,
            p_part_loss_hi: loss.2,
            p_part_over: over.0,
            p_part_over_lo: over.1,
            p_part_over_hi: over.2,
            p_part_under: under.0,
            p_part_under_lo: under.1,
            p_part_under_hi: under.2,
            p_part_band: band.0,
            p_part_band_lo: band.1,
            p_part_band_hi: band.2,
            p_scrap: scrap.0,
            p_scrap_lo: scrap.1,
            p_scrap_hi: scrap.2,
        }
    }
}

impl Open {
    fn new(variant: u64) -> Self {
        Open {
            variant,
            seen: 0,
            failed: false,
            defects: Defects::default(),
        }
    }
}
