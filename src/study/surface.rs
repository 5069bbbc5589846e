//! `[surface]` and the segments' path lengths: where the finished surface
//! is judged, the contact patch, the stock and the tolerance band
//! (docs/model.md §16), validated; and a variant's finished-surface error
//! at every station from what the engines record.

use super::keys::{self, Quantity};
use super::raw::{RawStudy, RawSurface};
use super::{MachineSpec, SegmentSpec, Study, StudyError};
use crate::model::surface::{SegmentTrack, SurfaceLayout};
use crate::model::SegmentMetrics;

/// The most stations a path may have: every variant records two impulses
/// per station, in memory and on the GPU.
pub const MAX_STATIONS: usize = 20_000;

/// `[surface]`, validated, SI units.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceSpec {
    /// Each segment's path length along the surface, m.
    pub lengths: Vec<f64>,
    pub station_spacing: f64,
    /// The contact patch: width w across the feed, length l along it, m.
    pub patch_width: f64,
    pub patch_length: f64,
    /// Material of the nominal casting above the finished dimension, m.
    pub stock: f64,
    /// The band of the finished-surface error e: `-tolerance_below <= e <= tolerance_above`, m.
    pub tolerance_above: f64,
    pub tolerance_below: f64,
}

impl SurfaceSpec {
    /// Which side of the band an error `e` (m) falls on.
    pub fn band(&self, e: f64) -> Band {
        if e > self.tolerance_above {
            Band::Above
        } else if e < -self.tolerance_below {
            Band::Below
        } else {
            Band::Inside
        }
    }
}

/// Where a finished-surface error lies against the band.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Band {
    /// Too little removed: casting skin left, oversize.
    Above,
    Inside,
    /// Too much removed: undersize.
    Below,
}

/// What validating the surface keys needs of the study's validation: the
/// file (for messages) and the list of keys read with their units.
pub(super) struct Keys<'a> {
    pub file: &'a std::path::Path,
    pub units: &'a mut Vec<(String, &'static str)>,
}

impl Keys<'_> {
    pub(super) fn invalid(&self, key: &str, value: String, allowed: String) -> StudyError {
        StudyError::Invalid {
            file: self.file.to_path_buf(),
            key: key.to_string(),
            value,
            allowed,
        }
    }
}

/// A number of the file checked against its quantity's rule (in SI: the
/// surface keys are lengths and speeds in m and m/s).
fn number(b: &mut Keys<'_>, q: &Quantity, key: &str, value: f64) -> Result<f64, StudyError> {
    b.units.push((key.to_string(), q.unit));
    if !(value.is_finite() && q.rule.admits((value, value), (value, value))) {
        let hint = q.rule.unit_hint(q.unit, (value, value), (value, value));
        return Err(b.invalid(
            key,
            super::diagnose::format_number(value),
            format!("{}{hint}", q.rule.describe(q.unit)),
        ));
    }
    Ok(value)
}

fn required(b: &mut Keys<'_>, q: &Quantity, value: Option<f64>, why: &str) -> Result<f64, StudyError> {
    match value {
        Some(v) => number(b, q, q.key, v),
        None => Err(StudyError::Missing {
            file: b.file.to_path_buf(),
            key: q.key.to_string(),
            allowed: format!("{why} (docs/study-keys.md)"),
        }),
    }
}

/// Each segment's path length: its `length`, else its own `feed_speed`
/// (or, on a contact segment, the path's) times its duration, else 0 on an
/// air move (the part plunges in or lifts off where it is). A contact
/// segment without either is refused where `[surface]` needs it.
fn segment_lengths(b: &mut Keys<'_>, raw: &RawStudy, needed: bool) -> Result<Vec<f64>, StudyError> {
    let path_feed = raw
        .path
        .feed_speed
        .map(|v| number(b, &keys::PATH_FEED_SPEED, keys::PATH_FEED_SPEED.key, v))
        .transpose()?;
    let mut lengths = Vec::with_capacity(raw.path.segment.len());
    for (j, s) in raw.path.segment.iter().enumerate() {
        let key = |field: &str| format!("path.segment[{j}].{field}");
        if let (Some(_), Some(_)) = (s.length, s.feed_speed) {
            return Err(b.invalid(
                &key("feed_speed"),
                super::diagnose::format_number(s.feed_speed.unwrap_or_default()),
                "give the segment's length or its feed_speed, not both".into(),
            ));
        }
        let contact = s.expect_contact != Some(false);
        let feed = s
            .feed_speed
            .map(|v| number(b, &keys::SEGMENT_FEED_SPEED, &key("feed_speed"), v))
            .transpose()?
            .or(path_feed.filter(|_| contact));
        let length = match (s.length, feed) {
            (Some(l), _) => number(b, &keys::SEGMENT_LENGTH, &key("length"), l)?,
            (None, Some(v)) => v * s.duration,
            (None, None) if !contact || !needed => 0.0,
            (None, None) => {
                return Err(StudyError::Missing {
                    file: b.file.to_path_buf(),
                    key: key("length"),
                    allowed: "[surface] needs every contact segment's path length along the part (length, m) or its feed speed (feed_speed, m/s, in the segment or once as path.feed_speed)".into(),
                })
            }
        };
        lengths.push(length);
    }
    Ok(lengths)
}

/// `[surface]` with the segments' lengths; `None` without the table (the
/// lengths and feed speeds are still checked where given).
pub(super) fn surface_table(
    b: &mut Keys<'_>,
    raw: &RawStudy,
    machine: &MachineSpec,
    segments: &[SegmentSpec],
) -> Result<Option<SurfaceSpec>, StudyError> {
    let lengths = segment_lengths(b, raw, raw.surface.is_some())?;
    let Some(s) = &raw.surface else {
        return Ok(None);
    };
    if machine.preston.is_none() || machine.belt_speed.is_none() {
        return Err(StudyError::Missing {
            file: b.file.to_path_buf(),
            key: "machine.preston".into(),
            allowed: "[surface] computes the removal by Preston's law: it needs machine.preston (m^2/N) and machine.belt_speed (m/s)".into(),
        });
    }
    let RawSurface {
        station_spacing,
        patch_width,
        patch_length,
        stock,
        tolerance_above,
        tolerance_below,
    } = s;
    let spacing_q = &keys::SURFACE_STATION_SPACING;
    let station_spacing = number(b, spacing_q, spacing_q.key, station_spacing.unwrap_or(1e-3))?;
    let spec = SurfaceSpec {
        station_spacing,
        patch_width: required(
            b,
            &keys::SURFACE_PATCH_WIDTH,
            *patch_width,
            "the contact patch's width across the feed",
        )?,
        patch_length: required(
            b,
            &keys::SURFACE_PATCH_LENGTH,
            *patch_length,
            "the contact patch's length along the feed",
        )?,
        stock: required(
            b,
            &keys::SURFACE_STOCK,
            *stock,
            "the machining stock of the nominal casting",
        )?,
        tolerance_above: required(
            b,
            &keys::SURFACE_TOLERANCE_ABOVE,
            *tolerance_above,
            "the band's upper side",
        )?,
        tolerance_below: required(
            b,
            &keys::SURFACE_TOLERANCE_BELOW,
            *tolerance_below,
            "the band's lower side",
        )?,
        lengths,
    };
    let stations: f64 = spec
        .lengths
        .iter()
        .map(|l| (l / station_spacing).round().max(1.0) * (*l > 0.0) as u8 as f64)
        .sum();
    let judged = segments
        .iter()
        .zip(&spec.lengths)
        .any(|(seg, &l)| seg.expect_contact && l > 0.0);
    if !judged {
        return Err(b.invalid(
            "path.segment",
            "no contact segment with a length".into(),
            "[surface] judges the contact segments' stations: give at least one contact segment a length or feed speed"
                .into(),
        ));
    }
    if stations > MAX_STATIONS as f64 {
        return Err(b.invalid(
            spacing_q.key,
            super::diagnose::format_number(station_spacing),
            format!(
                "the path's {:.0} m at this spacing gives {stations:.0} stations, at most {MAX_STATIONS} are allowed (each variant records two impulses per station): use a coarser spacing",
                spec.lengths.iter().sum::<f64>()
            ),
        ));
    }
    Ok(Some(spec))
}

impl Study {
    /// The stations and probes of the study's path, where it has `[surface]`.
    pub fn surface_layout(&self) -> Option<SurfaceLayout> {
        let spec = self.surface.as_ref()?;
        let tracks: Vec<SegmentTrack> = self
            .segments
            .iter()
            .zip(&spec.lengths)
            .map(|(s, &length)| SegmentTrack {
                length,
                steps: s.steps,
                contact: s.expect_contact,
            })
            .collect();
        Some(SurfaceLayout::new(&tracks, spec.station_spacing, spec.patch_length))
    }

    /// The finished-surface error at every station of `layout`, m:
    /// stock plus the casting offset there minus the removal depth, from a
    /// variant's `sample` and its impulses at the probes (docs/model.md §16).
    pub fn surface_errors(&self, layout: &SurfaceLayout, sample: &[f64], at_probes: &[f64]) -> Vec<f64> {
        let (Some(spec), Some(rate)) = (&self.surface, self.removal_rate(sample)) else {
            return Vec::new();
        };
        let depths = layout.depths(at_probes, rate, spec.patch_width);
        layout
            .stations
            .iter()
            .zip(depths)
            .map(|(s, depth)| {
                let (c0, c1) = (
                    self.casting_offset(s.segment, sample),
                    self.casting_offset(s.segment + 1, sample),
                );
                spec.stock + c0 + s.fraction * (c1 - c0) - depth
            })
            .collect()
    }

    /// Fills each segment's `error_min` and `error_max` (over its judged
    /// stations) from the variant's impulses at the probes.
    pub fn fill_surface_metrics(
        &self,
        layout: &SurfaceLayout,
        sample: &[f64],
        at_probes: &[f64],
        segments: &mut [SegmentMetrics],
    ) {
        let errors = self.surface_errors(layout, sample, at_probes);
        for (station, e) in layout.stations.iter().zip(errors).filter(|(s, _)| s.judged) {
            let m = &mut segments[station.segment];
            m.error_min = Some(m.error_min.map_or(e, |x| x.min(e)));
            m.error_max = Some(m.error_max.map_or(e, |x| x.max(e)));
        }
    }
}
