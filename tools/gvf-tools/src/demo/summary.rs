//! The summary of one demo episode: what the closed loop did (gaps, speed, deceleration,
//! alert and mode ticks, collision), printed one line per scenario.

/// What one closed-loop episode did.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSummary {
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Steps run.
    pub steps: u64,
    /// Smallest lead gap (front bumper to lead rear bumper), m; `None` without a lead.
    pub min_gap_m: Option<f64>,
    /// Lead gap at the end, m.
    pub final_gap_m: Option<f64>,
    /// Ego speed at the end, m/s.
    pub final_speed_mps: f64,
    /// Largest deceleration of the ego, m/s² (positive).
    pub max_decel_mps2: f64,
    /// Ticks with the rear alert at caution.
    pub caution_ticks: u64,
    /// Ticks with the rear alert at danger.
    pub danger_ticks: u64,
    /// Ticks in fail-safe.
    pub fail_safe_ticks: u64,
    /// Ticks in safety-decelerate.
    pub decelerate_ticks: u64,
    /// Collision, if any ("front" or "rear").
    pub collision: Option<String>,
}

impl std::fmt::Display for EpisodeSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let gap = |g: Option<f64>| g.map_or("-".to_string(), |g| format!("{g:.2} m"));
        write!(
            f,
            "{:<16} seed {:<3} steps {:>4}  min gap {:>9}  final gap {:>9}  final speed {:>5.2} m/s  max decel {:>5.2} m/s²  decel ticks {:>3}  rear alerts: caution {:>3} danger {:>3} ticks  fail-safe ticks {:>3}  collision {}",
            self.scenario,
            self.seed,
            self.steps,
            gap(self.min_gap_m),
            gap(self.final_gap_m),
            self.final_speed_mps,
            self.max_decel_mps2,
            self.decelerate_ticks,
            self.caution_ticks,
            self.danger_ticks,
            self.fail_safe_ticks,
            self.collision.as_deref().unwrap_or("none")
        )
    }
}
