//! Where the training loops say how far they are, for a front end to show (`bench run`
//! draws it as a progress line). Reporting changes nothing that is computed: a tick is sent
//! at the end of every convergence window ([`crate::converge::Monitor::push`]) of a monitor
//! with a label, to the one process-wide sink, if any.

use std::sync::RwLock;

/// How far one training is.
#[derive(Clone, Debug, PartialEq)]
pub struct Tick<'a> {
    /// What trains (e.g. `geometry`, `features ours`, `update`).
    pub label: &'a str,
    /// Iterations run.
    pub iteration: u32,
    /// The most it may run (the rule's maximum or the fixed count).
    pub max_iterations: u32,
    /// Mean loss of the window that just ended.
    pub window_loss: f64,
    /// Windows ended so far.
    pub windows: usize,
}

/// A receiver of ticks; called from whichever thread trains.
pub type Sink = Box<dyn Fn(&Tick<'_>) + Send + Sync>;

static SINK: RwLock<Option<Sink>> = RwLock::new(None);

/// Installs `sink` (or removes it with `None`) for every training in the process.
pub fn set_sink(sink: Option<Sink>) {
    if let Ok(mut s) = SINK.write() {
        *s = sink;
    }
}

/// Sends `tick` to the sink, if one is installed.
pub fn report(tick: &Tick<'_>) {
    if let Ok(s) = SINK.read()
        && let Some(sink) = s.as_ref()
    {
        sink(tick);
    }
}
