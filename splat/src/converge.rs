//! The budget rule of every training loop: run until the loss plateaus.
//!
//! The per-iteration loss is averaged over windows of `window` iterations (a window should
//! cover every training view at least once, so that the view-to-view spread averages out). A
//! training has converged at the end of window k >= 2 when that window's mean improves on the
//! previous window's by less than `rel_tol` of it: `0 <= (m[k-1] - m[k]) / m[k-1] < rel_tol`
//! (a window that rises, a refinement's transient or noise, is not a plateau: training goes
//! on). It stops there, or at `max_iterations` (then it is recorded as not converged). A window whose
//! mean rises above `divergence_factor` times the best window mean so far has diverged: the
//! training fails with that window's iteration.

use serde::{Deserialize, Serialize};

use crate::error::SplatError;

/// A convergence rule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Convergence {
    /// Iterations per averaging window (default: 32, two passes over 16 views).
    pub window: u32,
    /// Converged when a window's mean loss improves on the previous window's mean by less than
    /// this fraction of it (default: 0.01).
    pub rel_tol: f32,
    /// Iterations at most (default: 2000); a training that reaches it unconverged is flagged.
    pub max_iterations: u32,
    /// Diverged when a window's mean loss exceeds the best window mean by this factor
    /// (default: 3).
    pub divergence_factor: f32,
}

impl Default for Convergence {
    fn default() -> Self {
        Self {
            window: 32,
            rel_tol: 0.01,
            max_iterations: 2000,
            divergence_factor: 3.0,
        }
    }
}

impl Convergence {
    /// A rule with the given window, tolerance and maximum (default divergence factor).
    pub fn new(window: u32, rel_tol: f32, max_iterations: u32) -> Self {
        Self {
            window,
            rel_tol,
            max_iterations,
            ..Self::default()
        }
    }

    /// Checks that the rule can be met: a positive window, at most half the maximum (two
    /// windows are compared), a positive finite tolerance and a divergence factor above 1.
    /// `key` prefixes the field names in the error (`geometry.convergence`, ...).
    pub fn validate(&self, key: &'static str) -> Result<(), SplatError> {
        let bad = |problem: String| Err(SplatError::InvalidConfig { name: key, problem });
        if self.window == 0 {
            return bad("window must be at least 1".into());
        }
        if self.max_iterations < 2 * self.window {
            return bad(format!(
                "max_iterations {} is below two windows of {} (the rule compares two windows)",
                self.max_iterations, self.window
            ));
        }
        if !(self.rel_tol.is_finite() && self.rel_tol > 0.0) {
            return bad(format!("rel_tol {} must be positive", self.rel_tol));
        }
        if !(self.divergence_factor.is_finite() && self.divergence_factor > 1.0) {
            return bad(format!(
                "divergence_factor {} must be above 1",
                self.divergence_factor
            ));
        }
        Ok(())
    }

    /// A monitor applying this rule.
    pub fn monitor(&self) -> Monitor {
        self.monitor_for(None)
    }

    /// A monitor applying this rule, or with `fixed = Some(n)` running exactly `n` iterations:
    /// the plateau then only marks the record converged, and the count alone stops the
    /// training ([`Verdict::Exhausted`] at `n`); divergence fails it either way.
    pub fn monitor_for(&self, fixed: Option<u32>) -> Monitor {
        Monitor {
            rule: *self,
            fixed,
            iterations: 0,
            sum: 0.0,
            in_window: 0,
            window_means: Vec::new(),
            best: f64::INFINITY,
            converged: false,
            skip_next: false,
            label: None,
        }
    }
}

/// What the monitor says after an iteration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    /// Keep training.
    Continue,
    /// The plateau is reached: stop.
    Converged,
    /// The maximum is reached without a plateau: stop, flagged.
    Exhausted,
    /// The loss rose past the divergence factor.
    Diverged {
        /// The diverging window's mean loss.
        window_mean: f64,
        /// The best window mean before it.
        best: f64,
    },
}

/// The record of one training: what `results.json` keeps per field.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct FitRecord {
    /// Iterations run.
    pub iterations: u32,
    /// Mean loss of each window (the downsampled loss curve), in order.
    pub loss_curve: Vec<f64>,
    /// Whether the plateau rule stopped the training (false: it hit the maximum).
    pub converged: bool,
    /// Iterations per loss-curve point.
    pub window: u32,
}

/// Applies a [`Convergence`] rule to a stream of per-iteration losses.
#[derive(Clone, Debug)]
pub struct Monitor {
    rule: Convergence,
    fixed: Option<u32>,
    iterations: u32,
    sum: f64,
    in_window: u32,
    window_means: Vec<f64>,
    best: f64,
    converged: bool,
    skip_next: bool,
    label: Option<String>,
}

impl Monitor {
    /// The same monitor, reporting each window's end to [`crate::progress`] under `label`.
    #[must_use]
    pub fn labelled(mut self, label: impl Into<String>) -> Self {
        self.label = Some(label.into());
        self
    }

    /// The field changed shape (a densification step): the window in progress is not compared
    /// with the one before it, so a refinement's transient is neither a plateau nor a
    /// divergence.
    pub fn field_changed(&mut self) {
        self.skip_next = true;
    }

    /// Records one iteration's loss and says whether to go on.
    pub fn push(&mut self, loss: f32) -> Verdict {
        self.iterations += 1;
        self.sum += f64::from(loss);
        self.in_window += 1;
        if self.in_window == self.rule.window {
            let mean = self.sum / f64::from(self.in_window);
            self.sum = 0.0;
            self.in_window = 0;
            if let Some(label) = &self.label {
                crate::progress::report(&crate::progress::Tick {
                    label,
                    iteration: self.iterations,
                    max_iterations: self.max_iterations(),
                    window_loss: mean,
                    windows: self.window_means.len() + 1,
                });
            }
            if std::mem::take(&mut self.skip_next) {
                self.window_means.push(mean);
                self.best = self.best.min(mean);
                return self.limit();
            }
            if mean > f64::from(self.rule.divergence_factor) * self.best {
                let best = self.best;
                self.window_means.push(mean);
                return Verdict::Diverged {
                    window_mean: mean,
                    best,
                };
            }
            let previous = self.window_means.last().copied();
            self.window_means.push(mean);
            self.best = self.best.min(mean);
            if let Some(prev) = previous
                && prev > 0.0
                && (0.0..f64::from(self.rule.rel_tol)).contains(&((prev - mean) / prev))
            {
                self.converged = true;
                if self.fixed.is_none() {
                    return Verdict::Converged;
                }
            }
        }
        self.limit()
    }

    fn limit(&self) -> Verdict {
        if self.iterations >= self.max_iterations() {
            Verdict::Exhausted
        } else {
            Verdict::Continue
        }
    }

    /// Iterations recorded so far.
    pub fn iterations(&self) -> u32 {
        self.iterations
    }

    /// The most iterations this monitor lets run: the fixed count, or the rule's maximum.
    pub fn max_iterations(&self) -> u32 {
        self.fixed.unwrap_or(self.rule.max_iterations)
    }

    /// The rule applied.
    pub fn rule(&self) -> &Convergence {
        &self.rule
    }

    /// The record so far (a partial last window is appended as its own point).
    pub fn record(&self) -> FitRecord {
        let mut loss_curve = self.window_means.clone();
        if self.in_window > 0 {
            loss_curve.push(self.sum / f64::from(self.in_window));
        }
        FitRecord {
            iterations: self.iterations,
            loss_curve,
            converged: self.converged,
            window: self.rule.window,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(rule: Convergence, loss: impl Fn(u32) -> f32) -> (Verdict, FitRecord) {
        let mut m = rule.monitor();
        let mut i = 0;
        loop {
            let v = m.push(loss(i));
            i += 1;
            if v != Verdict::Continue {
                return (v, m.record());
            }
        }
    }

    #[test]
    fn stops_on_the_plateau_of_a_decaying_loss() {
        let rule = Convergence::new(10, 0.01, 10_000);
        // 1 + e^{-i / 50}: window means improve by less than 1 % once e^{-i/50} is small.
        let (v, rec) = run(rule, |i| 1.0 + (-(i as f32) / 50.0).exp());
        assert_eq!(v, Verdict::Converged);
        assert!(rec.converged);
        assert_eq!(rec.iterations % 10, 0, "stops at a window end");
        let n = rec.loss_curve.len();
        let (a, b) = (rec.loss_curve[n - 2], rec.loss_curve[n - 1]);
        assert!((a - b) / a < 0.01, "last improvement {a} -> {b}");
        let (c, d) = (rec.loss_curve[n - 3], rec.loss_curve[n - 2]);
        assert!(
            (c - d) / c >= 0.01,
            "the window before still improved: {c} -> {d}"
        );
    }

    #[test]
    fn a_loss_still_falling_at_the_maximum_is_flagged() {
        let rule = Convergence::new(10, 0.001, 100);
        let (v, rec) = run(rule, |i| 100.0 / (1.0 + i as f32));
        assert_eq!(v, Verdict::Exhausted);
        assert!(!rec.converged);
        assert_eq!(rec.iterations, 100);
        assert_eq!(rec.loss_curve.len(), 10);
    }

    #[test]
    fn a_rising_loss_diverges() {
        let rule = Convergence::new(5, 0.01, 1000);
        let (v, rec) = run(rule, |i| if i < 20 { 1.0 / (1.0 + i as f32) } else { 10.0 });
        assert!(matches!(v, Verdict::Diverged { .. }), "{v:?}");
        assert_eq!(rec.iterations, 25);
    }

    #[test]
    fn a_rise_below_the_divergence_factor_is_not_a_plateau() {
        let rule = Convergence::new(2, 0.01, 1000);
        let mut m = rule.monitor();
        for loss in [1.0, 1.0, 1.5, 1.5] {
            assert_eq!(m.push(loss), Verdict::Continue, "rising");
        }
        assert_eq!(m.push(1.495), Verdict::Continue);
        assert_eq!(m.push(1.495), Verdict::Converged, "flat after the rise");
    }

    #[test]
    fn a_labelled_monitor_reports_each_window_end_and_stops_the_same() {
        use std::sync::{Arc, Mutex};
        type Seen = Vec<(String, u32, u32, f64, usize)>;
        let seen: Arc<Mutex<Seen>> = Arc::default();
        let sink = Arc::clone(&seen);
        crate::progress::set_sink(Some(Box::new(move |t| {
            if t.label == "test-label" {
                sink.lock().unwrap().push((
                    t.label.to_owned(),
                    t.iteration,
                    t.max_iterations,
                    t.window_loss,
                    t.windows,
                ));
            }
        })));
        let rule = Convergence::new(2, 0.01, 100);
        let (mut plain, mut labelled) = (rule.monitor(), rule.monitor().labelled("test-label"));
        let losses = [4.0, 2.0, 1.0, 1.0, 1.0, 1.0];
        for l in losses {
            assert_eq!(plain.push(l), labelled.push(l));
        }
        crate::progress::set_sink(None);
        assert_eq!(plain.record(), labelled.record());
        let seen = seen.lock().unwrap().clone();
        assert_eq!(
            seen,
            [
                ("test-label".to_owned(), 2, 100, 3.0, 1),
                ("test-label".to_owned(), 4, 100, 1.0, 2),
                ("test-label".to_owned(), 6, 100, 1.0, 3),
            ]
        );
    }

    #[test]
    fn a_window_with_a_refinement_is_not_compared() {
        let rule = Convergence::new(4, 0.01, 1000);
        let mut m = rule.monitor();
        for _ in 0..4 {
            assert_eq!(m.push(1.0), Verdict::Continue);
        }
        m.field_changed();
        for _ in 0..4 {
            assert_eq!(m.push(1.0), Verdict::Continue, "flat, but just refined");
        }
        for _ in 0..3 {
            assert_eq!(m.push(1.0), Verdict::Continue);
        }
        assert_eq!(m.push(1.0), Verdict::Converged, "flat and compared");
    }

    #[test]
    fn a_fixed_count_runs_to_the_count_and_records_the_plateau() {
        let rule = Convergence::new(2, 0.01, 1000);
        let mut m = rule.monitor_for(Some(7));
        for _ in 0..6 {
            assert_eq!(
                m.push(1.0),
                Verdict::Continue,
                "flat, but the count decides"
            );
        }
        assert_eq!(m.push(1.0), Verdict::Exhausted);
        assert!(m.record().converged, "the plateau came before the count");
        let mut m = rule.monitor_for(Some(3));
        for _ in 0..2 {
            assert_eq!(m.push(1.0), Verdict::Continue);
        }
        assert_eq!(m.push(1.0), Verdict::Exhausted);
        assert!(!m.record().converged, "one window only: no plateau");
    }

    #[test]
    fn impossible_rules_are_refused_naming_the_key() {
        for rule in [
            Convergence::new(0, 0.01, 100),
            Convergence::new(64, 0.01, 100),
            Convergence::new(8, 0.0, 100),
            Convergence::new(8, f32::NAN, 100),
        ] {
            let e = rule.validate("features.convergence").expect_err("refused");
            assert!(e.to_string().contains("features.convergence"), "{e}");
        }
        Convergence::default()
            .validate("geometry.convergence")
            .expect("the default is valid");
    }
}
