//! Progress on stderr: a bar on a terminal, a line every few seconds in a
//! scheduler's log.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::numbers::count;

/// A bar over `total` items of `unit` (variants, grid points): position,
/// whole-number rate, elapsed time and ETA.
pub(super) fn progress_bar(total: u64, show: bool, unit: &'static str) -> ProgressBar {
    let target = if show {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    let bar = ProgressBar::with_draw_target(Some(total), target);
    let template = format!("{{bar:40}} {{pos}}/{{len}} {unit}  {{rate}}  elapsed {{elapsed}}  ETA {{eta}}");
    bar.set_style(
        ProgressStyle::with_template(&template)
            .map(|style| {
                style.with_key(
                    "rate",
                    move |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                        let _ = write!(w, "{}", format_rate(state.per_sec(), unit));
                    },
                )
            })
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.enable_steady_tick(Duration::from_millis(200));
    bar
}

/// A rate as people read it: `1 237 variants/s`, `0.42 points/s`.
pub(super) fn format_rate(per_second: f64, unit: &str) -> String {
    if per_second >= 10.0 {
        format!("{} {unit}/s", count(per_second.round() as u64))
    } else {
        format!("{per_second:.2} {unit}/s")
    }
}

/// How a batched run reports progress on stderr.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProgressMode {
    /// A bar with rate and ETA (stderr is a terminal).
    Bar,
    /// One line every few seconds (a scheduler's log).
    Lines,
    Hidden,
}

/// Progress reporting shared by the engine's worker threads.
pub(super) struct Progress {
    bar: Option<ProgressBar>,
    lines: bool,
    name: String,
    total: u64,
    done: AtomicU64,
    /// Done before this process started (a resumed run): not in the rate.
    resumed: AtomicU64,
    started: Instant,
    last_line: std::sync::Mutex<Instant>,
}

impl Progress {
    pub(super) fn new(mode: ProgressMode, name: &str, total: u64) -> Progress {
        let bar = (mode == ProgressMode::Bar).then(|| progress_bar(total, true, "variants"));
        Progress {
            bar,
            lines: mode == ProgressMode::Lines,
            name: name.to_string(),
            total,
            done: AtomicU64::new(0),
            resumed: AtomicU64::new(0),
            started: Instant::now(),
            last_line: std::sync::Mutex::new(Instant::now()),
        }
    }

    /// Counts `n` items done before this process (a resumed run's batches
    /// on disk): the position moves, the rate and ETA count only new work.
    pub(super) fn resume(&self, n: u64) {
        self.done.fetch_add(n, Ordering::Relaxed);
        self.resumed.fetch_add(n, Ordering::Relaxed);
        if let Some(bar) = &self.bar {
            bar.set_position(self.done.load(Ordering::Relaxed));
            bar.reset_eta();
        }
    }

    pub(super) fn add(&self, n: u64) {
        let now = self.done.fetch_add(n, Ordering::Relaxed) + n;
        if let Some(bar) = &self.bar {
            if now.is_multiple_of(64) || now == self.total {
                bar.set_position(now);
            }
        }
        if self.lines {
            let Ok(mut last) = self.last_line.try_lock() else {
                return;
            };
            if last.elapsed() >= Duration::from_secs(5) {
                *last = Instant::now();
                let elapsed = self.started.elapsed().as_secs_f64();
                let new_work = now - self.resumed.load(Ordering::Relaxed).min(now);
                let rate = new_work as f64 / elapsed.max(1e-9);
                let eta = (self.total - now) as f64 / rate.max(1e-9);
                eprintln!(
                    "{} {}: {}/{} variants ({:.1} %), {}, elapsed {}, ETA {}",
                    crate::output::description::utc_now(),
                    self.name,
                    count(now),
                    count(self.total),
                    100.0 * now as f64 / self.total as f64,
                    format_rate(rate, "variants"),
                    format_duration(elapsed),
                    format_duration(eta)
                );
            }
        }
    }

    pub(super) fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// A duration as people read it: 42s, 3m07s, 2h05m, 3d04h (a run's ETA or
/// work estimate).
pub(crate) fn format_duration(seconds: f64) -> String {
    let s = seconds.round() as u64;
    if s >= 86_400 {
        format!("{}d{:02}h", s / 86_400, (s % 86_400) / 3600)
    } else if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

#[cfg(test)]
mod tests {
    use super::{format_duration, format_rate};

    #[test]
    fn rates_read_without_decimals_they_do_not_need() {
        assert_eq!(format_rate(1236.5703, "variants"), "1 237 variants/s");
        assert_eq!(format_rate(0.4242, "points"), "0.42 points/s");
    }

    #[test]
    fn durations_read_as_hours_minutes_and_seconds() {
        assert_eq!(format_duration(0.4), "0s");
        assert_eq!(format_duration(59.4), "59s");
        assert_eq!(format_duration(59.6), "1m00s");
        assert_eq!(format_duration(61.0), "1m01s");
        assert_eq!(format_duration(3599.0), "59m59s");
        assert_eq!(format_duration(3600.0), "1h00m");
        assert_eq!(format_duration(2.0 * 3600.0 + 5.0 * 60.0 + 59.0), "2h05m");
        assert_eq!(format_duration(86_400.0 * 3.0 + 4.0 * 3600.0), "3d04h");
    }
}
