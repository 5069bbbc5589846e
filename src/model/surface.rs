//! The finished surface along the path, docs/model.md §16: stations along
//! the path, the contact patch that passes over them, and Preston's removal
//! depth at each from the normal force integrated while the patch covers it.
//!
//! Engines do not store the force history. They keep the cumulative
//! impulse `C(s) = ∫ Fn dt` over the time the patch centre has been at path
//! positions `<= s`, and record it where the patch centre passes the
//! *probes*: the two edges `x ± l/2` of every station's window. A
//! station's depth is then the impulse between its two edges, which is
//! exact for the trapezoidal force history and costs the kernels one
//! comparison per step.

/// One station: where the finished surface is judged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Station {
    /// Path position of the station, m from the path's start.
    pub position: f64,
    /// The segment it lies on.
    pub segment: usize,
    /// Its place within the segment, 0 at the start, 1 at the end (the
    /// casting offset is linear in between, docs/model.md §5).
    pub fraction: f64,
    /// On a contact segment: the band is judged here (air moves are not).
    pub judged: bool,
}

/// Where the patch centre passes a probe position: during local step
/// `step` (0-based: the step from step end `step` to `step + 1`) of
/// segment `segment`, at `fraction` of that step's advance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Probe {
    pub segment: usize,
    pub step: usize,
    pub fraction: f64,
}

/// One edge of a station's window: before the path (no impulse yet), or the
/// cumulative impulse at probe `i`.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Edge {
    Start,
    Probe(usize),
}

/// What the layout needs of one segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentTrack {
    /// Path length along the surface, m (0: the part dwells).
    pub length: f64,
    /// Integration steps of the segment.
    pub steps: usize,
    /// A contact segment (its stations are judged).
    pub contact: bool,
}

/// The stations and probes of one path, the same for every variant.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceLayout {
    pub stations: Vec<Station>,
    /// In the order the patch centre passes them; the last is the path's
    /// end (the whole impulse).
    pub probes: Vec<Probe>,
    /// Each station's window: the impulse before its trailing edge and
    /// before its leading edge.
    windows: Vec<(Edge, Edge)>,
    /// The window's length l, m. A window reaching before the path's start
    /// holds everything from the start (a dwell there included).
    patch_length: f64,
}

impl SurfaceLayout {
    /// The stations of a path with segments `tracks`: each segment of
    /// length `L > 0` gets `max(1, round(L/spacing))` stations at the
    /// centres of equal cells; the window of each is `patch_length` long.
    pub fn new(tracks: &[SegmentTrack], spacing: f64, patch_length: f64) -> SurfaceLayout {
        let starts = segment_starts(tracks);
        let total = starts.last().copied().unwrap_or(0.0);
        let mut stations = Vec::new();
        for (j, t) in tracks.iter().enumerate().filter(|(_, t)| t.length > 0.0) {
            let n = ((t.length / spacing).round() as usize).max(1);
            stations.extend((0..n).map(|i| {
                let fraction = (i as f64 + 0.5) / n as f64;
                Station {
                    position: starts[j] + fraction * t.length,
                    segment: j,
                    fraction,
                    judged: t.contact,
                }
            }));
        }
        // Edge positions inside the path, each once, in path order.
        let mut edges: Vec<f64> = stations
            .iter()
            .flat_map(|s| [s.position - patch_length / 2.0, s.position + patch_length / 2.0])
            .filter(|&x| x > 0.0 && x < total)
            .collect();
        edges.sort_by(f64::total_cmp);
        edges.dedup();
        let mut probes: Vec<Probe> = edges.iter().map(|&x| probe_at(tracks, &starts, x)).collect();
        let last = tracks.len() - 1;
        probes.push(Probe {
            segment: last,
            step: tracks[last].steps - 1,
            fraction: 1.0,
        });
        let total_probe = probes.len() - 1;
        let edge = |x: f64| {
            if x <= 0.0 {
                Edge::Start
            } else if x >= total {
                Edge::Probe(total_probe)
            } else {
                Edge::Probe(edges.partition_point(|&e| e < x))
            }
        };
        let windows = stations
            .iter()
            .map(|s| {
                (
                    edge(s.position - patch_length / 2.0),
                    edge(s.position + patch_length / 2.0),
                )
            })
            .collect();
        SurfaceLayout {
            stations,
            probes,
            windows,
            patch_length,
        }
    }

    /// The most probes one step passes (the GPU kernel unrolls a fixed number).
    pub fn most_probes_per_step(&self) -> usize {
        let mut most = 0;
        let mut run = 0;
        for (k, p) in self.probes.iter().enumerate() {
            let same = k > 0 && (self.probes[k - 1].segment, self.probes[k - 1].step) == (p.segment, p.step);
            run = if same { run + 1 } else { 1 };
            most = most.max(run);
        }
        most
    }

    /// The removal depth at every station, m: `rate/(w·l)` times the
    /// impulse inside the station's window, from the cumulative impulses
    /// `at_probes` (N·s, one per probe); `rate` is Kp·v_belt (m³/(N·s))
    /// and `patch_width` w (m).
    pub fn depths(&self, at_probes: &[f64], rate: f64, patch_width: f64) -> Vec<f64> {
        let scale = rate / (patch_width * self.patch_length);
        let value = |e: Edge| match e {
            Edge::Start => 0.0,
            Edge::Probe(i) => at_probes[i],
        };
        self.windows
            .iter()
            .map(|&(a, b)| scale * (value(b) - value(a)))
            .collect()
    }
}

/// Path position of every segment's start, and the path's length last.
fn segment_starts(tracks: &[SegmentTrack]) -> Vec<f64> {
    let mut starts = Vec::with_capacity(tracks.len() + 1);
    let mut s = 0.0;
    starts.push(s);
    for t in tracks {
        s += t.length;
        starts.push(s);
    }
    starts
}

/// The step during which the patch centre passes `x` (`0 <= x < total`):
/// the first step whose end lies beyond `x`, so that a dwell at `x` (a
/// segment of length 0) counts as before it.
fn probe_at(tracks: &[SegmentTrack], starts: &[f64], x: f64) -> Probe {
    let j = (0..tracks.len())
        .find(|&j| tracks[j].length > 0.0 && x < starts[j + 1])
        .expect("a position inside the path lies on a segment of positive length");
    let t = &tracks[j];
    let along = ((x - starts[j]) / t.length * t.steps as f64).max(0.0);
    let step = (along.floor() as usize).min(t.steps - 1);
    Probe {
        segment: j,
        step,
        fraction: (along - step as f64).clamp(0.0, 1.0),
    }
}

/// Records the cumulative impulse at the probes as a walk passes them, for
/// one variant: the reference every engine's lanes follow.
#[derive(Clone, Debug)]
pub struct ProbeRecorder<'a> {
    probes: &'a [Probe],
    next: usize,
    impulse: f64,
    pub at_probes: Vec<f64>,
}

impl<'a> ProbeRecorder<'a> {
    pub fn new(layout: &'a SurfaceLayout) -> Self {
        ProbeRecorder {
            probes: &layout.probes,
            next: 0,
            impulse: 0.0,
            at_probes: vec![0.0; layout.probes.len()],
        }
    }

    /// Adds step `step` of segment `segment` with the force `fn_start` at its
    /// start and `fn_end` at its end (N), time step `time_step` (s).
    pub fn record(&mut self, segment: usize, step: usize, fn_start: f64, fn_end: f64, time_step: f64) {
        let increment = 0.5 * (fn_start + fn_end) * time_step;
        while let Some(p) = self.probes.get(self.next) {
            if (p.segment, p.step) != (segment, step) {
                break;
            }
            self.at_probes[self.next] = self.impulse + p.fraction * increment;
            self.next += 1;
        }
        self.impulse += increment;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(length: f64, steps: usize, contact: bool) -> SegmentTrack {
        SegmentTrack { length, steps, contact }
    }

    /// Walks `tracks` with a force given as a function of the step end's
    /// path position and returns the depths at rate 1, width 1.
    fn depths_for(layout: &SurfaceLayout, tracks: &[SegmentTrack], force: impl Fn(f64) -> f64, dt: f64) -> Vec<f64> {
        let starts = segment_starts(tracks);
        let mut rec = ProbeRecorder::new(layout);
        for (j, t) in tracks.iter().enumerate() {
            for k in 0..t.steps {
                let s0 = starts[j] + t.length * k as f64 / t.steps as f64;
                let s1 = starts[j] + t.length * (k + 1) as f64 / t.steps as f64;
                rec.record(j, k, force(s0), force(s1), dt);
            }
        }
        layout.depths(&rec.at_probes, 1.0, 1.0)
    }

    /// A constant force F on a segment of length L in time T removes
    /// F·T/L per unit length: depth = rate·F/(w·v_feed) at every station
    /// whose window lies inside the segment, exactly.
    #[test]
    fn constant_force_removes_a_uniform_depth() {
        let tracks = [track(0.05, 5000, true)];
        let dt = 1e-4; // T = 0.5 s, v_feed = 0.1 m/s
        let layout = SurfaceLayout::new(&tracks, 1e-3, 4e-3);
        assert_eq!(layout.stations.len(), 50);
        let depths = depths_for(&layout, &tracks, |_| 40.0, dt);
        let (rate, w, v) = (3e-10, 0.02, 0.1);
        let expected = rate * 40.0 / (w * v);
        for (s, d) in layout.stations.iter().zip(&depths) {
            let d = d * rate / w;
            if s.position > 2e-3 && s.position < 0.05 - 2e-3 {
                assert!(
                    (d - expected).abs() <= 1e-12 * expected,
                    "{} m: {d} vs {expected}",
                    s.position
                );
            } else {
                // The window reaches past the path's ends: only what lies inside is removed.
                let inside = (s.position + 2e-3).min(0.05) - (s.position - 2e-3).max(0.0);
                let partial = expected * inside / 4e-3;
                assert!(
                    (d - partial).abs() <= 1e-9 * expected,
                    "{} m: {d} vs {partial}",
                    s.position
                );
            }
        }
    }

    /// The box window averages a force linear in the position: the depth
    /// at a station is the force at its centre over w·v, away from the ends.
    #[test]
    fn a_force_ramp_gives_a_depth_ramp() {
        let tracks = [track(0.1, 20000, true)];
        let dt = 5e-5; // v = 0.1 m/s
        let layout = SurfaceLayout::new(&tracks, 1e-3, 6e-3);
        let force = |s: f64| 20.0 + 400.0 * s;
        let depths = depths_for(&layout, &tracks, force, dt);
        for (s, d) in layout.stations.iter().zip(&depths) {
            if s.position > 3e-3 && s.position < 0.1 - 3e-3 {
                let expected = force(s.position) / 0.1;
                assert!(
                    (d - expected).abs() <= 1e-9 * expected,
                    "{}: {d} vs {expected}",
                    s.position
                );
            }
        }
    }

    /// A dwell (a segment of length 0) deposits its whole impulse at one
    /// position: every station whose window holds it gets impulse/(w·l).
    #[test]
    fn a_dwell_removes_at_its_position_only() {
        let tracks = [track(0.01, 100, true), track(0.0, 50, false), track(0.01, 100, true)];
        let layout = SurfaceLayout::new(&tracks, 1e-3, 2e-3);
        let starts = segment_starts(&tracks);
        let mut rec = ProbeRecorder::new(&layout);
        for (j, t) in tracks.iter().enumerate() {
            for k in 0..t.steps {
                let f = if j == 1 { 10.0 } else { 0.0 };
                rec.record(j, k, f, f, 1e-3);
            }
        }
        let depths = layout.depths(&rec.at_probes, 1.0, 1.0);
        let dwell = 10.0 * 50.0 * 1e-3 / 2e-3;
        for (s, d) in layout.stations.iter().zip(&depths) {
            let covers = (s.position - starts[1]).abs() <= 1e-3;
            let want = if covers { dwell } else { 0.0 };
            assert!((d - want).abs() < 1e-9, "{}: {d} vs {want}", s.position);
        }
        assert!(layout.stations.iter().zip(&depths).filter(|(_, d)| **d > 0.0).count() == 2);
    }

    /// Over stations whose windows lie inside the path, depth·spacing·w sums
    /// to rate times the impulse (conservation of the removed volume), for
    /// any force history.
    #[test]
    fn the_removed_volume_is_the_impulse_times_the_rate() {
        let tracks = [
            track(0.0, 30, false),
            track(0.04, 800, true),
            track(0.03, 700, true),
            track(0.0, 20, false),
        ];
        let layout = SurfaceLayout::new(&tracks, 1e-3, 5e-3);
        // Zero in the dwells, whose impulse sits on the tiles' common edges.
        let force = |j: usize, s: f64| match tracks[j].length > 0.0 {
            true => 30.0 + 25.0 * (s * 400.0).sin() + if s > 0.05 { 10.0 } else { 0.0 },
            false => 0.0,
        };
        let starts = segment_starts(&tracks);
        let mut rec = ProbeRecorder::new(&layout);
        let mut impulse = 0.0;
        for (j, t) in tracks.iter().enumerate() {
            for k in 0..t.steps {
                let s0 = starts[j] + t.length * k as f64 / t.steps as f64;
                let s1 = starts[j] + t.length * (k + 1) as f64 / t.steps as f64;
                let (f0, f1) = (force(j, s0), force(j, s1));
                rec.record(j, k, f0, f1, 1e-4);
                impulse += 0.5 * (f0 + f1) * 1e-4;
            }
        }
        assert!((rec.at_probes.last().unwrap() - impulse).abs() < 1e-12 * impulse);
        // Every 5th station's windows tile the path without overlap.
        let depths = layout.depths(&rec.at_probes, 1.0, 1.0);
        let tiled: f64 = (2..layout.stations.len()).step_by(5).map(|i| depths[i] * 5e-3).sum();
        assert!((tiled - impulse).abs() < 1e-9 * impulse, "{tiled} vs {impulse}");
    }

    #[test]
    fn air_moves_have_unjudged_stations_and_dwells_none() {
        let tracks = [track(0.002, 10, false), track(0.0, 10, false), track(0.003, 10, true)];
        let layout = SurfaceLayout::new(&tracks, 1e-3, 1e-3);
        let judged: Vec<bool> = layout.stations.iter().map(|s| s.judged).collect();
        assert_eq!(judged, [false, false, true, true, true]);
        assert_eq!(layout.stations[2].segment, 2);
        assert!((layout.stations[2].position - 0.0025).abs() < 1e-15);
        assert_eq!(
            *layout.probes.last().unwrap(),
            Probe {
                segment: 2,
                step: 9,
                fraction: 1.0
            }
        );
    }
}
