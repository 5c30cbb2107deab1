//! LCM I/O on [`gvf_lcm`], on the bus URL the daemon was given ([`bus_url`]): the receive thread
//! ([`spawn_receiver`]) with its input subscriptions ([`receiver`]), and the tick thread's
//! publisher ([`LcmSink`]), each on an LCM instance of its own.

mod publish;
mod receive;
mod socket_drops;
mod witness;

pub use publish::LcmSink;
pub use receive::{receiver, spawn_receiver, DRAIN_AT_STOP, OTHER_QUEUE_MESSAGES, RECEIVE_TIMEOUT};
pub use witness::{udpm_endpoint, Witness};

use std::ffi::OsStr;

use gvf_lcm::LcmError;

pub use crate::input::HandOver;

/// Why the bus could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// `LCM_DEFAULT_URL` is not text.
    #[error("LCM_DEFAULT_URL {0:?} is not valid UTF-8")]
    UrlNotUtf8(std::ffi::OsString),
    /// An LCM instance or one of its input subscriptions could not be set up (bad URL, no
    /// multicast route, ...).
    #[error("cannot set up LCM")]
    Lcm(#[source] LcmError),
    /// The receive thread could not be started.
    #[error("cannot start the receive thread")]
    Spawn(#[source] std::io::Error),
    /// The receive thread ended before reporting its set-up.
    #[error("the receive thread ended during set-up")]
    SetUpEnded,
}

/// The daemon's bus URL from `LCM_DEFAULT_URL` (`env_url`, as the program read it) and the
/// configuration's `bus.default_url`: the environment variable wins whenever it is set; an
/// empty value (either) stands for liblcm's own default, [`gvf_lcm::DEFAULT_URL`].
pub fn bus_url(env_url: Option<&OsStr>, config_default_url: &str) -> Result<String, BusError> {
    let url = match env_url {
        Some(v) => v
            .to_str()
            .ok_or_else(|| BusError::UrlNotUtf8(v.to_owned()))?,
        None => config_default_url,
    };
    Ok(if url.is_empty() {
        gvf_lcm::DEFAULT_URL
    } else {
        url
    }
    .to_owned())
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::time::Duration;

    use gvf_lcm::HandleOutcome;

    use super::*;
    use crate::config::Config;
    use crate::input::{InputCounters, InputDecoder, InputMsg};
    use crate::run::{Clock, MockClock};
    use msg_types::{EgoState, LcmMessage};

    #[test]
    fn the_environment_wins_and_empty_means_liblcms_default() {
        fn env(s: &str) -> Option<&OsStr> {
            Some(OsStr::new(s))
        }
        let cfg = "udpm://239.1.2.3:7667?ttl=0";
        assert_eq!(bus_url(None, cfg).unwrap(), cfg);
        assert_eq!(bus_url(env("memq://"), cfg).unwrap(), "memq://");
        assert_eq!(bus_url(env(""), cfg).unwrap(), gvf_lcm::DEFAULT_URL);
        assert_eq!(bus_url(None, "").unwrap(), gvf_lcm::DEFAULT_URL);
        use std::os::unix::ffi::OsStrExt;
        let e = bus_url(Some(OsStr::from_bytes(b"udpm://\xff")), cfg).unwrap_err();
        assert!(matches!(e, BusError::UrlNotUtf8(_)), "{e}");
    }

    /// memq:// delivers within one instance: the receiver's own instance publishes here.
    #[test]
    fn inputs_are_decoded_and_only_foreign_channels_count_as_unknown() {
        let config = Config::default();
        let counters = Arc::new(InputCounters::default());
        let decoder = InputDecoder::new(&config, counters.clone());
        let handover = HandOver::new(config.sensors.len(), 8, 1 << 20);
        let clock: Arc<dyn Clock> = Arc::new(MockClock::new(5_000_000));
        let mut lcm = receiver("memq://", &decoder, &handover, &clock, true, 4).unwrap();
        let ego = EgoState {
            utime: 42,
            ..Default::default()
        }
        .encode();
        lcm.publish(&config.bus.ego_state_channel, &ego).unwrap();
        lcm.publish(&config.bus.acc_command_channel, &[0; 8])
            .unwrap();
        lcm.publish("SOMEONE_ELSES", &[0; 8]).unwrap();
        lcm.publish(&format!("{}_X", config.bus.ego_state_channel), &ego)
            .unwrap();
        let mut handled = 0;
        while lcm.handle_timeout(Duration::from_millis(20)).unwrap() == HandleOutcome::Handled {
            handled += 1;
        }
        // The daemon's own output matches neither subscription: liblcm does not even queue it.
        assert_eq!(handled, 3);
        let c = counters.snapshot();
        assert_eq!((c.received, c.unknown_channel), (1, 2), "{c:?}");
        let got: Vec<_> = handover.drain().collect();
        assert_eq!(got.len(), 1);
        match &got[0] {
            InputMsg::Ego { ego: e, raw, .. } => {
                assert_eq!(e.utime, 42);
                assert_eq!(raw.as_deref(), Some(&ego[..]), "kept raw");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_bad_url_is_a_set_up_error_naming_it() {
        let e = LcmSink::new("nosuch://").err().unwrap();
        let chain = crate::DaemonError::from(e).report();
        assert!(chain.contains("nosuch://"), "{chain}");
    }
}
