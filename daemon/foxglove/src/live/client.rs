//! A minimal Foxglove WebSocket client of the live view, for its tests and the loop benchmark:
//! the handshake, masked text frames, server frames read whole, and a subscriber thread that
//! takes every advertised channel and counts what arrives.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use super::ws::opcode;

/// A connected client (blocking socket, 5 s read timeout).
#[derive(Debug)]
pub struct Client {
    s: TcpStream,
    buf: Vec<u8>,
}

impl Client {
    /// Connects to `addr` offering `protocol`; returns the client and the server's response
    /// head (status line and headers).
    pub fn connect(addr: SocketAddr, protocol: &str) -> std::io::Result<(Self, String)> {
        let mut s = TcpStream::connect(addr)?;
        s.set_read_timeout(Some(Duration::from_secs(5)))?;
        write!(
            s,
            "GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
             Sec-WebSocket-Protocol: {protocol}\r\n\r\n"
        )?;
        let mut head = Vec::new();
        let mut b = [0u8; 1];
        while !head.ends_with(b"\r\n\r\n") {
            if s.read(&mut b)? == 0 {
                break;
            }
            head.push(b[0]);
        }
        Ok((
            Self { s, buf: Vec::new() },
            String::from_utf8_lossy(&head).into_owned(),
        ))
    }

    /// The socket.
    pub fn stream(&mut self) -> &mut TcpStream {
        &mut self.s
    }

    /// Bytes read but not yet taken as frames.
    pub fn pending(&self) -> &[u8] {
        &self.buf
    }

    /// Adds bytes read off the socket by the caller.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Sends a masked text frame.
    pub fn send_text(&mut self, text: &str) -> std::io::Result<()> {
        let mut f = vec![0x80 | opcode::TEXT];
        let n = text.len();
        if n < 126 {
            f.push(0x80 | n as u8);
        } else if n <= usize::from(u16::MAX) {
            f.push(0x80 | 126);
            f.extend_from_slice(&(n as u16).to_be_bytes());
        } else {
            f.push(0x80 | 127);
            f.extend_from_slice(&(n as u64).to_be_bytes());
        }
        let mask = [1u8, 2, 3, 4];
        f.extend_from_slice(&mask);
        f.extend(text.bytes().enumerate().map(|(i, x)| x ^ mask[i % 4]));
        self.s.write_all(&f)
    }

    /// The next server frame: (opcode, payload).
    pub fn next_frame(&mut self) -> std::io::Result<(u8, Vec<u8>)> {
        loop {
            if self.buf.len() >= 2 {
                let op = self.buf[0] & 0x0F;
                let head = match self.buf[1] & 0x7F {
                    126 if self.buf.len() >= 4 => Some((
                        usize::from(u16::from_be_bytes([self.buf[2], self.buf[3]])),
                        4,
                    )),
                    127 if self.buf.len() >= 10 => Some((
                        u64::from_be_bytes(self.buf[2..10].try_into().expect("8 bytes")) as usize,
                        10,
                    )),
                    126 | 127 => None,
                    n => Some((usize::from(n), 2)),
                };
                if let Some((len, at)) = head.filter(|&(len, at)| self.buf.len() >= at + len) {
                    let payload = self.buf[at..at + len].to_vec();
                    self.buf.drain(..at + len);
                    return Ok((op, payload));
                }
            }
            let mut chunk = [0u8; 65536];
            let n = self.s.read(&mut chunk)?;
            if n == 0 {
                return Err(std::io::ErrorKind::UnexpectedEof.into());
            }
            self.buf.extend_from_slice(&chunk[..n]);
        }
    }

    /// The next text message as JSON (binary frames skipped).
    pub fn next_json(&mut self) -> std::io::Result<serde_json::Value> {
        loop {
            let (op, p) = self.next_frame()?;
            if op == opcode::TEXT {
                return serde_json::from_slice(&p).map_err(std::io::Error::other);
            }
        }
    }

    /// The next JSON message of operation `op` (others skipped).
    pub fn next_op(&mut self, op: &str) -> std::io::Result<serde_json::Value> {
        loop {
            let m = self.next_json()?;
            if m["op"] == op {
                return Ok(m);
            }
        }
    }

    /// The id of `topic`, from the advertisements that follow.
    pub fn channel_id(&mut self, topic: &str) -> std::io::Result<u64> {
        loop {
            let m = self.next_op("advertise")?;
            let found = m["channels"]
                .as_array()
                .into_iter()
                .flatten()
                .find(|c| c["topic"] == topic)
                .and_then(|c| c["id"].as_u64());
            if let Some(id) = found {
                return Ok(id);
            }
        }
    }
}

/// What a subscriber received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Received {
    /// Channels advertised.
    pub channels: u64,
    /// Message-data frames.
    pub messages: u64,
    /// Their bytes.
    pub bytes: u64,
}

/// Connects to `addr` and, on its own thread, subscribes to every channel as it is
/// advertised and reads everything until `stop` (or the server closes).
pub fn spawn_subscriber(
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
) -> std::io::Result<JoinHandle<std::io::Result<Received>>> {
    let (mut c, head) = Client::connect(addr, "foxglove.sdk.v1")?;
    if !head.starts_with("HTTP/1.1 101") {
        return Err(std::io::Error::other(format!("handshake refused: {head}")));
    }
    c.s.set_read_timeout(Some(Duration::from_millis(100)))?;
    Ok(std::thread::spawn(move || {
        let mut r = Received::default();
        let mut next_sub = 1u64;
        while !stop.load(Ordering::Relaxed) {
            let (op, p) = match c.next_frame() {
                Ok(f) => f,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    continue
                }
                Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => break,
                Err(e) => return Err(e),
            };
            match op {
                opcode::BINARY => {
                    r.messages += 1;
                    r.bytes += p.len() as u64;
                }
                opcode::TEXT => {
                    let m: serde_json::Value =
                        serde_json::from_slice(&p).map_err(std::io::Error::other)?;
                    if m["op"] != "advertise" {
                        continue;
                    }
                    let subs: Vec<serde_json::Value> = m["channels"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .filter_map(|ch| ch["id"].as_u64())
                        .map(|id| {
                            next_sub += 1;
                            serde_json::json!({ "id": next_sub - 1, "channelId": id })
                        })
                        .collect();
                    r.channels += subs.len() as u64;
                    let req = serde_json::json!({ "op": "subscribe", "subscriptions": subs });
                    c.send_text(&req.to_string())?;
                }
                opcode::CLOSE => break,
                _ => {}
            }
        }
        Ok(r)
    }))
}
