//! Closed-loop simulation on the LCM bus ([`run_closed_loop`]): publish SENSOR_POINTS, EGO_STATE
//! and SIM_TRUTH every 20 Hz step and apply the latest ACC_COMMAND.target_speed_mps to the ego, in
//! real time or in lockstep.

use anyhow::{bail, Context, Result};
use gvf_sim::msgs::{ego_state_msg, fill_point_cloud, sim_truth_msg, EPOCH_BASE_US};
use gvf_sim::sensors::{default_rig, default_rig_with_lidar, SensorFrame};
use gvf_sim::world::STEP_US;
use gvf_sim::{CollisionKind, EgoCommand, ScenarioSpec, Truth, World};
use msg_types::{channels, AccCommand, LcmMessage};
use std::collections::VecDeque;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Lockstep: publish the step's messages again when no command has answered them this long.
pub const REPUBLISH_AFTER: Duration = Duration::from_millis(200);

/// Closed-loop options.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopOptions {
    pub lidar: Option<(usize, usize)>,
    pub lockstep: bool,
    pub lockstep_timeout_s: f64,
    /// The LCM URL (`gvf-tools sim` takes `LCM_DEFAULT_URL`).
    pub bus_url: String,
}

/// What a closed-loop run did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClosedLoopSummary {
    pub steps: u64,
    /// Commands taken off the bus: applied ones, and in lockstep the stale ones dropped
    /// (commands still queued when the run ends are not counted).
    pub commands: u64,
    /// Lockstep: commands dropped because they answered an earlier step.
    pub stale_commands: u64,
    /// Lockstep: steps published again because no command answered them in time.
    pub republished_steps: u64,
    pub collision: Option<CollisionKind>,
}

/// Refuse a multicast bus outside the private namespace of scripts/netns-run.
fn check_bus_url(url: &str) -> Result<()> {
    let inside = std::env::var("GVF_NETNS_INSIDE").is_ok_and(|v| v == "1");
    let allowed = std::env::var("GVF_SIM_ALLOW_UDPM").is_ok_and(|v| v == "1");
    if url.starts_with("udpm://") && !inside && !allowed {
        bail!(
            "LCM_DEFAULT_URL is {:?}: multicast only inside a private namespace (scripts/netns-run gvf-tools sim ...), \
             or set GVF_SIM_ALLOW_UDPM=1 on a vehicle network",
            url
        );
    }
    Ok(())
}

fn wall_clock_us() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}

/// One step's encoded messages in publish order, kept for a lockstep re-publish; the buffers
/// are reused from step to step (a LIDAR cloud is megabytes).
#[derive(Default)]
struct StepMessages {
    msgs: Vec<(&'static str, Vec<u8>)>,
    len: usize,
}

impl StepMessages {
    fn clear(&mut self) {
        self.len = 0;
    }

    /// An empty buffer for the next message, on `channel`.
    fn next(&mut self, channel: &'static str) -> &mut Vec<u8> {
        if self.len == self.msgs.len() {
            self.msgs.push((channel, Vec::new()));
        }
        let (c, bytes) = &mut self.msgs[self.len];
        self.len += 1;
        *c = channel;
        bytes.clear();
        bytes
    }

    fn publish(&self, lcm: &mut gvf_lcm::Lcm) -> Result<()> {
        for (channel, bytes) in &self.msgs[..self.len] {
            lcm.publish(channel, bytes)?;
        }
        Ok(())
    }
}

/// Lockstep: the first queued command computed from the step's EGO_STATE (`ego_utime` equal
/// to its utime); the commands before it answered an earlier step (a tick that ran before
/// this step's messages arrived) and are dropped. A command computed from a newer state than
/// the step's means the daemon latched states from another source, which would make every
/// step "answered": an error. Every command taken off the queue is counted.
fn take_answer(
    inbox: &mut VecDeque<AccCommand>,
    step_ego_utime: i64,
    s: &mut ClosedLoopSummary,
) -> Result<Option<AccCommand>> {
    while let Some(c) = inbox.pop_front() {
        s.commands += 1;
        if c.ego_utime == step_ego_utime {
            return Ok(Some(c));
        }
        if c.ego_utime > step_ego_utime {
            bail!(
                "lockstep: an ACC_COMMAND answers EGO_STATE utime {} but this step's is {}: \
                 another EGO_STATE publisher on the bus, or a daemon that latched a later run \
                 (restart it)",
                c.ego_utime,
                step_ego_utime
            );
        }
        s.stale_commands += 1;
    }
    Ok(None)
}

/// Run `spec` to its end on the bus; `on_step` sees every published step's truth.
///
/// Lockstep is one step per ACC_COMMAND computed from that step's EGO_STATE: a command whose
/// `ego_utime` is older answers an earlier step and is dropped; a step not answered within
/// [`REPUBLISH_AFTER`] is published again, so a daemon that missed it, e.g. while it was still
/// loading its models, picks it up. The bus URL comes from the command
/// ([`ClosedLoopOptions::bus_url`]); `udpm://` is refused outside a private namespace
/// (scripts/netns-run).
pub fn run_closed_loop(
    spec: &ScenarioSpec,
    seed: u64,
    opts: &ClosedLoopOptions,
    mut on_step: impl FnMut(&Truth),
) -> Result<ClosedLoopSummary> {
    check_bus_url(&opts.bus_url)?;
    let mut lcm = gvf_lcm::Lcm::new(&opts.bus_url).context("LCM instance")?;
    // The handler runs inside `handle_timeout`; the loop moves its commands to the inbox.
    let (command_tx, commands) = std::sync::mpsc::channel();
    lcm.subscribe_message(
        channels::ACC_COMMAND,
        move |_, m: Result<&AccCommand, _>| match m {
            Ok(m) => {
                let _ = command_tx.send(m.clone());
            }
            Err(e) => tracing::warn!("undecodable ACC_COMMAND: {e}"),
        },
    )?;
    let mut inbox: VecDeque<AccCommand> = VecDeque::new();
    let rig = match opts.lidar {
        Some((b, c)) => default_rig_with_lidar(b, c),
        None => default_rig(),
    };
    let mut world = World::with_rig(spec, seed, rig);
    // Lockstep is deterministic (fixed epoch); real time stamps with the wall clock the daemon ticks on.
    let base_us = if opts.lockstep {
        EPOCH_BASE_US
    } else {
        wall_clock_us()
    };
    let mut target_mps = world.ego().speed_mps;
    let mut frame = SensorFrame::default();
    let mut pc = msg_types::PointCloud::default();
    let mut s = ClosedLoopSummary::default();
    let mut step_msgs = StepMessages::default();
    let start = Instant::now();
    loop {
        let t_us = world.time_us();
        world.sense(&mut frame);
        // Clouds first, then the ego state: a command computed from this EGO_STATE saw them.
        step_msgs.clear();
        for cloud in &frame.clouds {
            fill_point_cloud(cloud, t_us, &mut pc);
            pc.utime = base_us + t_us;
            pc.encode_into(step_msgs.next(channels::SENSOR_POINTS));
        }
        let mut ego = ego_state_msg(&world.ego(), t_us);
        ego.utime = base_us + t_us;
        let truth = world.truth();
        let mut tm = sim_truth_msg(&truth);
        tm.utime = base_us + t_us;
        ego.encode_into(step_msgs.next(channels::EGO_STATE));
        tm.encode_into(step_msgs.next(channels::SIM_TRUTH));
        step_msgs.publish(&mut lcm)?;
        on_step(&truth);
        if world.is_done() {
            break;
        }
        if opts.lockstep {
            let deadline =
                Instant::now() + Duration::from_secs_f64(opts.lockstep_timeout_s.max(0.001));
            let mut republish_at = Instant::now() + REPUBLISH_AFTER;
            let cmd = loop {
                if let Some(c) = take_answer(&mut inbox, ego.utime, &mut s)? {
                    break c;
                }
                let now = Instant::now();
                if now >= republish_at {
                    step_msgs.publish(&mut lcm)?;
                    s.republished_steps += 1;
                    republish_at = now + REPUBLISH_AFTER;
                }
                if now >= deadline {
                    bail!(
                        "lockstep: no ACC_COMMAND answering the EGO_STATE of t = {:.2} s within {} s",
                        t_us as f64 * 1e-6,
                        opts.lockstep_timeout_s
                    );
                }
                // Whatever the outcome, the loop re-checks the inbox and the deadline.
                let _ = lcm.handle_timeout(
                    (deadline - now)
                        .min(republish_at.saturating_duration_since(now))
                        .max(Duration::from_millis(1)),
                );
                inbox.extend(commands.try_iter());
            };
            target_mps = cmd.target_speed_mps;
        } else {
            let next = start + Duration::from_micros(((s.steps + 1) as i64 * STEP_US) as u64);
            loop {
                let now = Instant::now();
                if now >= next {
                    break;
                }
                let _ = lcm.handle_timeout(next - now);
            }
            inbox.extend(commands.try_iter());
            s.commands += inbox.len() as u64;
            if let Some(cmd) = inbox.pop_back() {
                target_mps = cmd.target_speed_mps;
            }
            inbox.clear();
        }
        if !target_mps.is_finite() {
            tracing::warn!("non-finite ACC_COMMAND target; braking to a stop");
            target_mps = 0.0;
        }
        world.step(EgoCommand::TargetSpeed(target_mps));
        s.steps += 1;
    }
    s.collision = world.truth().collision;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(ego_utime: i64, target_speed_mps: f64) -> AccCommand {
        AccCommand {
            ego_utime,
            target_speed_mps,
            ..Default::default()
        }
    }

    #[test]
    fn lockstep_drops_commands_that_answer_an_earlier_step() {
        let mut s = ClosedLoopSummary::default();
        // A fail-safe command from before the vehicle was heard (0), one for the previous
        // step, then this step's answer and the next one's.
        let mut q: VecDeque<_> = [cmd(0, 0.0), cmd(950, 1.0), cmd(1000, 2.0), cmd(1050, 3.0)]
            .into_iter()
            .collect();
        let a = take_answer(&mut q, 1000, &mut s).unwrap().unwrap();
        assert_eq!(a.target_speed_mps, 2.0);
        assert_eq!((s.commands, s.stale_commands, q.len()), (3, 2, 1));
        // The next step's answer is the next command.
        let b = take_answer(&mut q, 1050, &mut s).unwrap().unwrap();
        assert_eq!(b.target_speed_mps, 3.0);
        // Nothing answers a later step yet.
        assert!(take_answer(&mut q, 1100, &mut s).unwrap().is_none());
        assert_eq!((s.commands, s.stale_commands, q.len()), (4, 2, 0));
    }

    #[test]
    fn lockstep_refuses_a_daemon_that_answers_a_newer_state() {
        let mut s = ClosedLoopSummary::default();
        let mut q: VecDeque<_> = [cmd(5000, 1.0)].into_iter().collect();
        let e = take_answer(&mut q, 1000, &mut s).unwrap_err().to_string();
        assert!(e.contains("5000") && e.contains("1000"), "{e}");
    }
}
