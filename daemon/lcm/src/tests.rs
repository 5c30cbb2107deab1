//! Tests of the binding on `memq://` (one instance publishing and handling its own messages)
//! and on `file://` logs written with `msg_types::log`; no network.

use std::os::fd::AsRawFd;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use msg_types::log::LogWriter;
use msg_types::{AccCommand, DecodeErrorKind, EgoState, LcmMessage};

use crate::instance::reads_log;
use crate::{HandleOutcome, Lcm, LcmError, Received};

const WAIT: Duration = Duration::from_millis(50);

type Seen = Arc<Mutex<Vec<(&'static str, Option<String>, Vec<u8>)>>>;

fn recorder(seen: &Seen, name: &'static str) -> impl FnMut(Received<'_>) + Send + 'static {
    let seen = seen.clone();
    move |r| {
        seen.lock()
            .unwrap()
            .push((name, r.channel.map(str::to_owned), r.data.to_vec()))
    }
}

/// Handle until a timeout; the number of messages handled.
fn drain(lcm: &mut Lcm) -> usize {
    let mut handled = 0;
    while lcm.handle_timeout(WAIT).unwrap() == HandleOutcome::Handled {
        handled += 1;
    }
    handled
}

#[test]
fn each_subscription_gets_the_channels_it_matches() {
    let seen: Seen = Arc::default();
    let mut lcm = Lcm::new("memq://").unwrap();
    lcm.subscribe("(SENSOR_POINTS|EGO_STATE)", recorder(&seen, "inputs"))
        .unwrap();
    lcm.subscribe(".*", recorder(&seen, "all")).unwrap();
    lcm.publish("EGO_STATE", &[1, 2, 3]).unwrap();
    lcm.publish("SENSOR_POINTS_X", &[]).unwrap();
    assert_eq!(drain(&mut lcm), 2);
    let some = |s: &str| Some(s.to_string());
    assert_eq!(
        *seen.lock().unwrap(),
        vec![
            ("inputs", some("EGO_STATE"), vec![1, 2, 3]),
            ("all", some("EGO_STATE"), vec![1, 2, 3]),
            // Anchored: a longer name is not an input channel.
            ("all", some("SENSOR_POINTS_X"), vec![]),
        ]
    );
}

#[test]
fn a_quiet_instance_times_out_and_stamps_what_it_receives() {
    let mut lcm = Lcm::new("memq://").unwrap();
    assert_eq!(lcm.url(), "memq://");
    assert_eq!(
        lcm.handle_timeout(Duration::ZERO).unwrap(),
        HandleOutcome::TimedOut
    );
    let (tx, rx) = mpsc::channel();
    lcm.subscribe("A", move |r| {
        let _ = tx.send(r.recv_utime_us);
    })
    .unwrap();
    let before_us = wall_clock_us();
    lcm.publish("A", b"x").unwrap();
    assert_eq!(lcm.handle_timeout(WAIT).unwrap(), HandleOutcome::Handled);
    let stamp_us = rx.try_recv().unwrap();
    assert!(
        (before_us..=wall_clock_us()).contains(&stamp_us),
        "{stamp_us}"
    );
    // `handle` blocks until a message is ready.
    lcm.publish("A", b"y").unwrap();
    assert_eq!(lcm.handle().unwrap(), HandleOutcome::Handled);
}

fn wall_clock_us() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as i64
}

#[test]
fn typed_subscriptions_decode_and_report_what_does_not() {
    let mut lcm = Lcm::new("memq://").unwrap();
    let (tx, rx) = mpsc::channel();
    lcm.subscribe_message("ACC_COMMAND", move |r, m: Result<&AccCommand, _>| {
        let _ = tx.send((r.channel.map(str::to_owned), m.cloned()));
    })
    .unwrap();
    let cmd = AccCommand {
        utime: 5,
        target_speed_mps: 12.5,
        ..Default::default()
    };
    lcm.publish_message("ACC_COMMAND", &cmd).unwrap();
    // Another type, and a cut-off message, on the same channel.
    lcm.publish_message("ACC_COMMAND", &EgoState::default())
        .unwrap();
    let bytes = cmd.encode();
    lcm.publish("ACC_COMMAND", &bytes[..bytes.len() - 1])
        .unwrap();
    lcm.publish_message("ACC_COMMAND", &cmd).unwrap();
    assert_eq!(drain(&mut lcm), 4);
    let got: Vec<_> = rx.try_iter().collect();
    assert_eq!(got.len(), 4);
    assert!(got
        .iter()
        .all(|(ch, _)| ch.as_deref() == Some("ACC_COMMAND")));
    assert_eq!(got[0].1, Ok(cmd.clone()));
    assert_eq!(
        got[1].1.as_ref().unwrap_err().kind(),
        DecodeErrorKind::BadFingerprint
    );
    assert_eq!(
        got[2].1.as_ref().unwrap_err().kind(),
        DecodeErrorKind::Truncated
    );
    // The reused message decodes afresh after a failure.
    assert_eq!(got[3].1, Ok(cmd));
}

#[test]
fn bad_urls_channels_and_patterns_are_named_errors() {
    assert!(matches!(Lcm::new(""), Err(LcmError::EmptyUrl)));
    let e = Lcm::new("nosuch://").err().unwrap();
    assert!(matches!(e, LcmError::Create { .. }), "{e}");
    assert!(e.to_string().contains("nosuch://"), "{e}");
    let e = Lcm::new("memq://\0").err().unwrap();
    assert!(matches!(e, LcmError::UrlNul { .. }), "{e}");
    assert!(std::error::Error::source(&e).is_some());

    let mut lcm = Lcm::new("memq://").unwrap();
    let e = lcm.subscribe("A\0B", |_| {}).unwrap_err();
    assert!(matches!(e, LcmError::ChannelNul { .. }), "{e}");
    let e = lcm.subscribe("(unclosed", |_| {}).unwrap_err();
    assert!(
        matches!(&e, LcmError::Subscribe { pattern, .. } if pattern == "(unclosed"),
        "{e}"
    );
    let e = lcm.publish("BAD\0NAME", &[1]).unwrap_err();
    assert!(e.to_string().contains("BAD\\0NAME") && e.to_string().contains("memq://"));

    let other = Lcm::new("memq://").unwrap().subscribe("A", |_| {}).unwrap();
    assert!(matches!(
        lcm.set_queue_capacity(&other, 1),
        Err(LcmError::NotSubscribed { .. })
    ));
    assert!(matches!(
        lcm.unsubscribe(other),
        Err(LcmError::NotSubscribed { .. })
    ));
}

#[test]
fn publishing_many_channels_works_past_the_cache() {
    let seen: Seen = Arc::default();
    let mut lcm = Lcm::new("memq://").unwrap();
    lcm.subscribe("CH_.*", recorder(&seen, "all")).unwrap();
    for round in 0..2u8 {
        for i in 0..40 {
            lcm.publish(&format!("CH_{i}"), &[round]).unwrap();
        }
    }
    assert_eq!(drain(&mut lcm), 80);
    let seen = seen.lock().unwrap();
    assert_eq!(seen.len(), 80);
    assert_eq!(seen[79].1.as_deref(), Some("CH_39"));
    assert_eq!(seen[79].2, vec![1]);
}

/// memq:// hands messages over synchronously and has no queue to limit: the limit's effect
/// (liblcm dropping the newest) shows on udpm://, in the daemon's integration tests
/// (`a_starved_receive_thread_loses_nothing_inside_liblcm`). Here: it is accepted, and leaves
/// delivery alone.
#[test]
fn a_queue_limit_is_set_on_a_live_subscription() {
    let seen: Seen = Arc::default();
    let mut lcm = Lcm::new("memq://").unwrap();
    let sub = lcm.subscribe("A", recorder(&seen, "a")).unwrap();
    lcm.set_queue_capacity(&sub, 2).unwrap();
    lcm.set_queue_capacity(&sub, 0).unwrap();
    lcm.set_queue_capacity(&sub, usize::MAX).unwrap();
    for i in 0..3u8 {
        lcm.publish("A", &[i]).unwrap();
    }
    assert_eq!(drain(&mut lcm), 3);
    assert_eq!(seen.lock().unwrap().len(), 3);
    lcm.unsubscribe(sub).unwrap();
}

#[test]
fn unsubscribed_and_dropped_handlers_are_released() {
    let token = Arc::new(());
    let seen: Seen = Arc::default();
    let mut lcm = Lcm::new("memq://").unwrap();
    let t = token.clone();
    let gone = lcm
        .subscribe("A", move |_| {
            let _ = &t;
        })
        .unwrap();
    let t = token.clone();
    lcm.subscribe("A", move |_| {
        let _ = &t;
    })
    .unwrap();
    lcm.subscribe("A", recorder(&seen, "kept")).unwrap();
    assert_eq!(Arc::strong_count(&token), 3);
    lcm.unsubscribe(gone).unwrap();
    assert_eq!(Arc::strong_count(&token), 2);
    lcm.publish("A", &[1]).unwrap();
    assert_eq!(drain(&mut lcm), 1);
    assert_eq!(seen.lock().unwrap().len(), 1);
    drop(lcm);
    assert_eq!(Arc::strong_count(&token), 1);
}

#[test]
fn the_descriptor_becomes_readable_when_a_message_is_ready() {
    let mut lcm = Lcm::new("memq://").unwrap();
    lcm.subscribe(".*", |_| {}).unwrap();
    let readable = |lcm: &Lcm| {
        let mut pfd = libc::pollfd {
            fd: lcm.fileno().unwrap().as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        unsafe { libc::poll(&mut pfd, 1, 20) == 1 }
    };
    assert!(!readable(&lcm));
    lcm.publish("A", &[1]).unwrap();
    assert!(readable(&lcm));
    assert_eq!(lcm.handle().unwrap(), HandleOutcome::Handled);
    assert!(!readable(&lcm));
}

#[test]
fn an_instance_moves_to_another_thread() {
    fn is_send<T: Send>() {}
    is_send::<Lcm>();
    let mut lcm = Lcm::new("memq://").unwrap();
    let (tx, rx) = mpsc::channel();
    lcm.subscribe("A", move |r| {
        let _ = tx.send(r.data.to_vec());
    })
    .unwrap();
    lcm.publish("A", &[7, 8]).unwrap();
    let handled = std::thread::spawn(move || drain(&mut lcm)).join().unwrap();
    assert_eq!(handled, 1);
    assert_eq!(rx.try_recv().unwrap(), vec![7, 8]);
}

/// A log of `n` ego states on EGO_STATE and one undecodable event on OTHER in the middle.
fn write_log(path: &std::path::Path, n: i64) -> Vec<(String, Vec<u8>)> {
    let mut w = LogWriter::create(path).unwrap();
    let mut events = Vec::new();
    for k in 0..n {
        let ego = EgoState {
            utime: k,
            ..Default::default()
        };
        let bytes = ego.encode();
        w.write_event(1_000 + k, "EGO_STATE", &bytes).unwrap();
        events.push(("EGO_STATE".to_string(), bytes));
        if k == n / 2 {
            w.write_event(1_000 + k, "OTHER", b"not a message").unwrap();
            events.push(("OTHER".to_string(), b"not a message".to_vec()));
        }
    }
    w.flush().unwrap();
    events
}

fn temp_log(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("gvf_lcm-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("events.lcmlog")
}

#[test]
fn a_file_log_is_read_in_order_to_its_end() {
    let path = temp_log("read");
    let events = write_log(&path, 5);
    let url = format!("file://{}?speed=0", path.display());
    let mut lcm = Lcm::new(&url).unwrap();
    let seen: Seen = Arc::default();
    lcm.subscribe(".*", recorder(&seen, "raw")).unwrap();
    let (tx, rx) = mpsc::channel();
    lcm.subscribe_message("EGO_STATE|OTHER", move |_, m: Result<&EgoState, _>| {
        let _ = tx.send(m.map(|e| e.utime).map_err(|e| e.kind()));
    })
    .unwrap();
    let mut outcomes = Vec::new();
    loop {
        let o = lcm.handle_timeout(Duration::from_secs(2)).unwrap();
        outcomes.push(o);
        if o != HandleOutcome::Handled {
            break;
        }
    }
    assert_eq!(outcomes.len(), events.len() + 1, "{outcomes:?}");
    assert_eq!(outcomes.last(), Some(&HandleOutcome::EndOfLog));
    // Past the end, every call says so at once.
    assert_eq!(lcm.handle().unwrap(), HandleOutcome::EndOfLog);
    assert_eq!(
        lcm.handle_timeout(Duration::ZERO).unwrap(),
        HandleOutcome::EndOfLog
    );
    let raw: Vec<_> = seen
        .lock()
        .unwrap()
        .iter()
        .map(|(_, ch, d)| (ch.clone().unwrap(), d.clone()))
        .collect();
    assert_eq!(raw, events);
    let typed: Vec<_> = rx.try_iter().collect();
    assert_eq!(
        typed,
        vec![
            Ok(0),
            Ok(1),
            Ok(2),
            Err(DecodeErrorKind::BadFingerprint),
            Ok(3),
            Ok(4)
        ]
    );
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn a_missing_log_is_a_create_error_and_write_mode_is_not_a_reader() {
    let e = Lcm::new("file:///nonexistent-dir/x.lcmlog").err().unwrap();
    assert!(matches!(e, LcmError::Create { .. }), "{e}");
    assert!(reads_log("file:///x.lcmlog"));
    assert!(reads_log("file:///x.lcmlog?speed=0&mode=r"));
    assert!(!reads_log("file:///x.lcmlog?mode=w"));
    assert!(reads_log("file:///x.lcmlog?mode=w&mode=r"));
    assert!(!reads_log("memq://"));
    assert!(!reads_log("udpm://239.255.76.67:7667?ttl=0"));
}

#[test]
fn a_write_mode_log_takes_what_is_published() {
    let path = temp_log("write");
    let url = format!("file://{}?mode=w", path.display());
    let mut lcm = Lcm::new(&url).unwrap();
    let cmd = AccCommand {
        utime: 9,
        ..Default::default()
    };
    lcm.publish_message("ACC_COMMAND", &cmd).unwrap();
    lcm.publish("RAW", &[1, 2]).unwrap();
    drop(lcm);
    let got: Vec<_> = msg_types::log::LogReader::open(&path)
        .unwrap()
        .map(|e| e.unwrap())
        .map(|e| (e.channel.clone(), e.data.clone()))
        .collect();
    assert_eq!(
        got,
        vec![
            ("ACC_COMMAND".to_string(), cmd.encode()),
            ("RAW".to_string(), vec![1, 2])
        ]
    );
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}
