//! The bus witness: a second UDP socket on the daemon's LCM multicast group (`udpm://` URLs only)
//! that reads only the LCM header of each datagram and counts the messages on the daemon's input
//! channels, so that witnessed − decoded, `monitor_stats_t.msgs_undelivered`, shows what liblcm
//! dropped ([`crate::bus`]).

use std::io;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::os::fd::AsRawFd;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use socket2::{Domain, SockAddr, Socket, Type};

use crate::input::{ChannelClass, InputDecoder};
use crate::run::StopSignal;

/// liblcm's default multicast group and port (`udpm://` with no address).
pub const DEFAULT_GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 76, 67);
/// See [`DEFAULT_GROUP`].
pub const DEFAULT_PORT: u16 = 7667;

const MAGIC_SHORT: u32 = 0x4c43_3032; // "LC02"
const MAGIC_FRAGMENT: u32 = 0x4c43_3033; // "LC03"
/// Header bytes before the channel: LC02 magic + sequence number.
const SHORT_HEADER: usize = 8;
/// LC03: magic, sequence number, message size, fragment offset, fragment no, fragment count.
const FRAGMENT_HEADER: usize = 20;
/// Enough for either header and the longest LCM channel name (63) with its NUL.
const READ_BYTES: usize = FRAGMENT_HEADER + 64;
/// Receive buffer asked for (the kernel caps it at `net.core.rmem_max`): the witness reads
/// fast, but a 2.6 MB cloud arrives as ~40 datagrams at once.
const RECEIVE_BUFFER_BYTES: usize = 4 << 20;
/// How long one read waits: bounds how long the witness takes to notice a stop request.
const READ_TIMEOUT: Duration = Duration::from_millis(20);

/// The multicast group and port of a `udpm://` URL; `None` for other providers, and for the
/// forms this parser does not read the way liblcm does (a group not in dotted-quad form).
/// The port is read like liblcm's `strtol(…, 0)`: `0x` hexadecimal, a leading `0` octal.
pub fn udpm_endpoint(url: &str) -> Option<(Ipv4Addr, u16)> {
    let target = url.strip_prefix("udpm://")?;
    let target = target.split('?').next().unwrap_or("");
    if target.is_empty() {
        return Some((DEFAULT_GROUP, DEFAULT_PORT));
    }
    let (group, port) = match target.split_once(':') {
        Some((g, p)) => (g, parse_port(p)?),
        None => (target, DEFAULT_PORT),
    };
    let group: Ipv4Addr = group.parse().ok()?;
    group.is_multicast().then_some((group, port))
}

/// A port as C's `strtol(s, NULL, 0)` reads it (whole string, in range).
fn parse_port(s: &str) -> Option<u16> {
    let (digits, radix) = if let Some(hex) = s.strip_prefix("0x").or(s.strip_prefix("0X")) {
        (hex, 16)
    } else if s.len() > 1 && s.starts_with('0') {
        (&s[1..], 8)
    } else {
        (s, 10)
    };
    u16::from_str_radix(digits, radix).ok()
}

/// The channel of the message a datagram starts, if it starts one (`LC02`, or `LC03` fragment
/// 0); `None` for later fragments and anything that is not LCM.
///
/// LCM's UDP wire format: a short message is one datagram `"LC02"`, sequence number, channel
/// (NUL-terminated), payload; a long one is fragmented into `"LC03"` datagrams (sequence number,
/// message size, fragment offset, fragment number, fragment count, all big-endian), and only
/// fragment 0 carries the channel. So one message is one `LC02` datagram or one `LC03` fragment 0;
/// a message whose fragment 0 the kernel dropped on both sockets is counted by neither (the
/// kernel's drop count covers it).
pub fn channel_of(datagram: &[u8]) -> Option<&[u8]> {
    let word = |at: usize| -> Option<u32> {
        Some(u32::from_be_bytes(
            datagram.get(at..at + 4)?.try_into().ok()?,
        ))
    };
    let start = match word(0)? {
        MAGIC_SHORT => SHORT_HEADER,
        MAGIC_FRAGMENT => {
            let fragment_no = u16::from_be_bytes(datagram.get(16..18)?.try_into().ok()?);
            if fragment_no != 0 {
                return None;
            }
            FRAGMENT_HEADER
        }
        _ => return None,
    };
    let rest = datagram.get(start..)?;
    let end = rest.iter().position(|&b| b == 0)?;
    Some(&rest[..end])
}

/// The witness's socket, bound and joined to the group.
///
/// Witnessed − decoded is what never reached the decoder: liblcm drops a message, counting nothing,
/// when its queue for the receive thread is full. While messages flow it also includes those still
/// queued inside liblcm. Once the bus is quiet it is exact, with two caveats:
/// - it is a lower bound if this socket dropped a message's first datagram (its drops are reported
///   at exit as `witness drops`), or missed messages that arrived in the moment between liblcm's
///   socket opening and the witness starting to count;
/// - the witness stops after the receive thread, so at exit it includes input messages that arrived
///   after the daemon stopped receiving (0 on a quiet bus).
pub struct Witness {
    socket: UdpSocket,
}

impl Witness {
    /// A socket bound to `group:port`, sharing the port with liblcm's (both set
    /// `SO_REUSEADDR`), that receives only that group's datagrams (`IP_MULTICAST_ALL` off: not
    /// other groups joined on the same port, nor unicast to it).
    pub fn open(group: Ipv4Addr, port: u16) -> io::Result<Self> {
        // Close-on-exec, as socket2 makes every socket.
        let socket = Socket::new(Domain::IPV4, Type::DGRAM, None)?;
        socket.set_reuse_address(true)?;
        socket.set_recv_buffer_size(RECEIVE_BUFFER_BYTES)?;
        socket.set_multicast_all_v4(false)?;
        socket.bind(&SockAddr::from(SocketAddrV4::new(group, port)))?;
        socket.join_multicast_v4(&group, &Ipv4Addr::UNSPECIFIED)?;
        socket.set_read_timeout(Some(READ_TIMEOUT))?;
        Ok(Self {
            socket: socket.into(),
        })
    }

    /// The socket's inode (to leave its own drops out of the daemon's kernel-drop count).
    pub fn inode(&self) -> u64 {
        crate::bus::socket_drops::inode_of(self.socket.as_raw_fd())
    }

    /// Start counting input-channel messages into `decoder`'s counters until `stop`. Whatever
    /// the socket holds already (from before liblcm's own socket existed) is discarded first.
    /// At the end the socket's own kernel drops are stored as `witness_dropped`.
    pub fn spawn(self, decoder: InputDecoder, stop: Arc<StopSignal>) -> io::Result<JoinHandle<()>> {
        let mut buf = [0u8; READ_BYTES];
        self.socket.set_nonblocking(true)?;
        while self.socket.recv(&mut buf).is_ok() {}
        self.socket.set_nonblocking(false)?;
        std::thread::Builder::new()
            .name("gvf-witness".into())
            .spawn(move || {
                let count = |datagram: &[u8]| {
                    let Some(channel) = channel_of(datagram) else {
                        return;
                    };
                    let class = decoder.classify_name(std::str::from_utf8(channel).ok());
                    if matches!(class, ChannelClass::SensorPoints | ChannelClass::EgoState) {
                        decoder.counters().witnessed.fetch_add(1, Ordering::Relaxed);
                    }
                };
                while !stop.is_requested() {
                    // A datagram longer than the buffer is truncated: only its header is read.
                    if let Ok(n) = self.socket.recv(&mut buf) {
                        count(&buf[..n]);
                    }
                }
                // What arrived before the stop is counted too.
                if self.socket.set_nonblocking(true).is_ok() {
                    while let Ok(n) = self.socket.recv(&mut buf) {
                        count(&buf[..n]);
                    }
                }
                let drops = crate::bus::socket_drops::udp_drops_of_inode(self.inode());
                decoder
                    .counters()
                    .witness_dropped
                    .store(drops, Ordering::Relaxed);
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_of_udpm_urls() {
        let g = Ipv4Addr::new(239, 255, 76, 67);
        assert_eq!(udpm_endpoint("udpm://"), Some((g, 7667)));
        assert_eq!(udpm_endpoint("udpm://?ttl=0"), Some((g, 7667)));
        assert_eq!(
            udpm_endpoint("udpm://239.1.2.3:9000?ttl=0&recv_buf_size=1"),
            Some((Ipv4Addr::new(239, 1, 2, 3), 9000))
        );
        assert_eq!(
            udpm_endpoint("udpm://239.1.2.3"),
            Some((Ipv4Addr::new(239, 1, 2, 3), 7667))
        );
        assert_eq!(udpm_endpoint("udpm://10.0.0.1:7667"), None, "not multicast");
        assert_eq!(udpm_endpoint("udpm://239.1.2.3:x"), None);
        // The port as liblcm's strtol(…, 0) reads it.
        assert_eq!(
            udpm_endpoint("udpm://239.1.2.3:0x1df3"),
            Some((Ipv4Addr::new(239, 1, 2, 3), 7667))
        );
        assert_eq!(
            udpm_endpoint("udpm://239.1.2.3:07667"),
            Some((Ipv4Addr::new(239, 1, 2, 3), 4023))
        );
        assert_eq!(udpm_endpoint("udpm://239.1.2.3:70000"), None);
        assert_eq!(
            udpm_endpoint("udpm://4009754691:7667"),
            None,
            "inet_aton form not read"
        );
        assert_eq!(udpm_endpoint("memq://"), None);
        assert_eq!(udpm_endpoint("file:///tmp/x.lcmlog"), None);
    }

    #[test]
    fn a_message_is_its_short_datagram_or_its_fragment_zero() {
        let mut short = b"LC02".to_vec();
        short.extend_from_slice(&7u32.to_be_bytes());
        short.extend_from_slice(b"EGO_STATE\0payload");
        assert_eq!(channel_of(&short), Some(&b"EGO_STATE"[..]));

        let fragment = |no: u16| {
            let mut d = b"LC03".to_vec();
            d.extend_from_slice(&8u32.to_be_bytes()); // sequence number
            d.extend_from_slice(&100_000u32.to_be_bytes()); // message size
            d.extend_from_slice(&0u32.to_be_bytes()); // fragment offset
            d.extend_from_slice(&no.to_be_bytes());
            d.extend_from_slice(&2u16.to_be_bytes()); // fragments in the message
            d.extend_from_slice(b"SENSOR_POINTS\0data");
            d
        };
        assert_eq!(channel_of(&fragment(0)), Some(&b"SENSOR_POINTS"[..]));
        assert_eq!(
            channel_of(&fragment(1)),
            None,
            "later fragments start nothing"
        );

        assert_eq!(channel_of(b"LC02\0\0\0\x01NO_NUL"), None, "channel cut off");
        assert_eq!(channel_of(b"LC0"), None);
        assert_eq!(channel_of(b"XXXXXXXXCHANNEL\0"), None);
        assert_eq!(channel_of(&[]), None);
    }
}
