//! One finished episode of the experiments (case, seed, controller, metrics, trace): what the
//! runner collects and the report, the plots and the traces read.

use super::cases::Case;
use super::controllers::ControllerKind;
use super::episode::TracePoint;
use super::metrics::EpisodeMetrics;

/// One finished episode.
#[derive(Debug, Clone)]
pub struct EpisodeRecord {
    pub case: Case,
    pub seed: u64,
    pub controller: ControllerKind,
    pub metrics: EpisodeMetrics,
    pub trace: Vec<TracePoint>,
}
