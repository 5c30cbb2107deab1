//! The WebSocket layer of the live view (RFC 6455, server side, on std sockets): the opening
//! handshake with the Foxglove subprotocols, the frames the server sends and a reader of the
//! frames a client sends.

use std::io::{Read, Write};
use std::net::TcpStream;

use sha1::{Digest, Sha1};

/// The subprotocols the live view speaks, in the order it prefers them: the SDK's name for
/// protocol v1 (inline schemas) and the older name of the same protocol.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// Longest opening request read before the connection is refused.
const MAX_REQUEST_BYTES: usize = 16 << 10;

/// Longest message a client may send (its messages are small JSON requests).
pub const MAX_CLIENT_MESSAGE_BYTES: usize = 1 << 20;

/// Frame opcodes (RFC 6455 §5.2).
pub mod opcode {
    /// Continuation of a fragmented message.
    pub const CONTINUATION: u8 = 0x0;
    /// UTF-8 text.
    pub const TEXT: u8 = 0x1;
    /// Binary data.
    pub const BINARY: u8 = 0x2;
    /// Close.
    pub const CLOSE: u8 = 0x8;
    /// Ping.
    pub const PING: u8 = 0x9;
    /// Pong.
    pub const PONG: u8 = 0xA;
}

/// Why an opening handshake failed (the client got an HTTP error, or nothing if it hung up).
#[derive(Debug, thiserror::Error)]
pub enum HandshakeError {
    /// Reading the request or writing the answer failed.
    #[error("connection failed during the WebSocket handshake")]
    Io(#[from] std::io::Error),
    /// The request is not a WebSocket upgrade this server accepts.
    #[error("refused the WebSocket handshake: {0}")]
    Refused(String),
}

/// The `Sec-WebSocket-Accept` value for a client's key (RFC 6455 §4.2.2).
pub fn accept_key(key: &str) -> String {
    let mut h = Sha1::new();
    h.update(key.trim().as_bytes());
    h.update(b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11");
    let mut out = String::new();
    crate::bridge::base64(&h.finalize(), &mut out);
    out
}

/// Reads the opening request from `stream` and answers it: the subprotocol agreed after a
/// `101 Switching Protocols`, or an error after a `400` (not a WebSocket request, no
/// subprotocol of ours offered). Bytes the client sent after the request are returned too.
pub fn handshake(stream: &mut TcpStream) -> Result<(&'static str, Vec<u8>), HandshakeError> {
    let mut buf = Vec::with_capacity(1024);
    let end = loop {
        if let Some(i) = find(&buf, b"\r\n\r\n") {
            break i + 4;
        }
        if buf.len() > MAX_REQUEST_BYTES {
            return refuse(stream, "request headers too long");
        }
        let mut chunk = [0u8; 2048];
        let n = stream.read(&mut chunk)?;
        if n == 0 {
            return Err(HandshakeError::Refused(
                "the client closed during the request".into(),
            ));
        }
        buf.extend_from_slice(&chunk[..n]);
    };
    let rest = buf[end..].to_vec();
    let Ok(head) = std::str::from_utf8(&buf[..end]) else {
        return refuse(stream, "request is not UTF-8");
    };
    let mut lines = head.split("\r\n");
    let request_line = lines.next().unwrap_or_default();
    if !request_line.starts_with("GET ") {
        return refuse(stream, "only GET upgrades to a WebSocket");
    }
    let (mut key, mut upgrade, mut version) = (None, false, None);
    let mut offered: Vec<&str> = Vec::new();
    for line in lines {
        let Some((name, value)) = line.split_once(':') else {
            continue;
        };
        let value = value.trim();
        match name.trim().to_ascii_lowercase().as_str() {
            "upgrade" => upgrade = value.eq_ignore_ascii_case("websocket"),
            "sec-websocket-key" => key = Some(value),
            "sec-websocket-version" => version = Some(value),
            "sec-websocket-protocol" => offered.extend(value.split(',').map(str::trim)),
            _ => {}
        }
    }
    let Some(key) = key.filter(|_| upgrade) else {
        return refuse(stream, "not a WebSocket upgrade request");
    };
    if version != Some("13") {
        return refuse(stream, "WebSocket version 13 is required");
    }
    let Some(protocol) = SUBPROTOCOLS.iter().find(|p| offered.contains(p)) else {
        return refuse(
            stream,
            "missing expected sec-websocket-protocol header (foxglove.sdk.v1 or foxglove.websocket.v1)",
        );
    };
    let answer = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Accept: {}\r\nSec-WebSocket-Protocol: {protocol}\r\n\r\n",
        accept_key(key)
    );
    stream.write_all(answer.as_bytes())?;
    Ok((protocol, rest))
}

fn refuse<T>(stream: &mut TcpStream, why: &str) -> Result<T, HandshakeError> {
    let answer = format!(
        "HTTP/1.1 400 Bad Request\r\nContent-Type: text/plain\r\nContent-Length: {}\r\n\
         Connection: close\r\n\r\n{why}",
        why.len()
    );
    let _ = stream.write_all(answer.as_bytes());
    Err(HandshakeError::Refused(why.into()))
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// Appends one unfragmented, unmasked server frame header for a payload of `len` bytes.
pub fn frame_header(out: &mut Vec<u8>, opcode: u8, len: usize) {
    out.push(0x80 | opcode);
    if len < 126 {
        out.push(len as u8);
    } else if len <= usize::from(u16::MAX) {
        out.push(126);
        out.extend_from_slice(&(len as u16).to_be_bytes());
    } else {
        out.push(127);
        out.extend_from_slice(&(len as u64).to_be_bytes());
    }
}

/// Appends a whole server frame.
pub fn frame(out: &mut Vec<u8>, opcode: u8, payload: &[u8]) {
    frame_header(out, opcode, payload.len());
    out.extend_from_slice(payload);
}

/// A client message, reassembled from its frames and unmasked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClientFrame {
    /// A text message.
    Text(String),
    /// A binary message.
    Binary(Vec<u8>),
    /// A ping with its payload (to be answered by a pong).
    Ping(Vec<u8>),
    /// A pong.
    Pong,
    /// A close request (status code if given).
    Close(Option<u16>),
}

/// Why a client's bytes end the connection (the server answers with this close code).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// RFC 6455 violated (unmasked client frame, reserved bits, bad fragmentation, a control
    /// frame too long or fragmented, text not UTF-8): close code 1002 (1007 for UTF-8).
    #[error("WebSocket protocol error: {0}")]
    Protocol(&'static str),
    /// A message longer than [`MAX_CLIENT_MESSAGE_BYTES`]: close code 1009.
    #[error("client message longer than {MAX_CLIENT_MESSAGE_BYTES} bytes")]
    TooBig,
}

impl FrameError {
    /// The close code the server sends for it.
    pub fn close_code(&self) -> u16 {
        match self {
            FrameError::Protocol("text message is not UTF-8") => 1007,
            FrameError::Protocol(_) => 1002,
            FrameError::TooBig => 1009,
        }
    }
}

/// Reassembles client frames from the bytes read off the socket.
#[derive(Debug, Default)]
pub struct FrameReader {
    buf: Vec<u8>,
    /// The opcode and payload of a fragmented message in progress.
    partial: Option<(u8, Vec<u8>)>,
}

impl FrameReader {
    /// Takes bytes read from the socket.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete message, `None` if more bytes are needed.
    pub fn next_frame(&mut self) -> Result<Option<ClientFrame>, FrameError> {
        loop {
            let Some((fin, op, payload, used)) = parse_frame(&self.buf)? else {
                if self.buf.len() > MAX_CLIENT_MESSAGE_BYTES + 14 {
                    return Err(FrameError::TooBig);
                }
                return Ok(None);
            };
            self.buf.drain(..used);
            match op {
                opcode::PING => return Ok(Some(ClientFrame::Ping(payload))),
                opcode::PONG => return Ok(Some(ClientFrame::Pong)),
                opcode::CLOSE => {
                    let code =
                        (payload.len() >= 2).then(|| u16::from_be_bytes([payload[0], payload[1]]));
                    return Ok(Some(ClientFrame::Close(code)));
                }
                opcode::CONTINUATION => {
                    let Some((_, data)) = self.partial.as_mut() else {
                        return Err(FrameError::Protocol("continuation without a message"));
                    };
                    if data.len() + payload.len() > MAX_CLIENT_MESSAGE_BYTES {
                        return Err(FrameError::TooBig);
                    }
                    data.extend_from_slice(&payload);
                    if fin {
                        let (op, data) = self.partial.take().expect("checked above");
                        return message(op, data).map(Some);
                    }
                }
                opcode::TEXT | opcode::BINARY => {
                    if self.partial.is_some() {
                        return Err(FrameError::Protocol("new message inside a fragmented one"));
                    }
                    if fin {
                        return message(op, payload).map(Some);
                    }
                    self.partial = Some((op, payload));
                }
                _ => return Err(FrameError::Protocol("reserved opcode")),
            }
        }
    }
}

fn message(op: u8, data: Vec<u8>) -> Result<ClientFrame, FrameError> {
    if op == opcode::TEXT {
        String::from_utf8(data)
            .map(ClientFrame::Text)
            .map_err(|_| FrameError::Protocol("text message is not UTF-8"))
    } else {
        Ok(ClientFrame::Binary(data))
    }
}

/// One frame read off the socket: FIN, opcode, unmasked payload, bytes it took.
type RawFrame = (bool, u8, Vec<u8>, usize);

/// The frame at the start of `b`, or `None` if `b` does not hold all of it yet.
fn parse_frame(b: &[u8]) -> Result<Option<RawFrame>, FrameError> {
    if b.len() < 2 {
        return Ok(None);
    }
    let (fin, rsv, op) = (b[0] & 0x80 != 0, b[0] & 0x70, b[0] & 0x0F);
    if rsv != 0 {
        return Err(FrameError::Protocol("reserved bits set"));
    }
    if b[1] & 0x80 == 0 {
        return Err(FrameError::Protocol("client frames must be masked"));
    }
    let (len, mut at) = match b[1] & 0x7F {
        126 if b.len() >= 4 => (u64::from(u16::from_be_bytes([b[2], b[3]])), 4),
        127 if b.len() >= 10 => (
            u64::from_be_bytes(b[2..10].try_into().expect("8 bytes")),
            10,
        ),
        126 | 127 => return Ok(None),
        n => (u64::from(n), 2),
    };
    if op >= 0x8 && (!fin || len > 125) {
        return Err(FrameError::Protocol(
            "control frames are short and unfragmented",
        ));
    }
    if len > MAX_CLIENT_MESSAGE_BYTES as u64 {
        return Err(FrameError::TooBig);
    }
    let len = len as usize;
    if b.len() < at + 4 + len {
        return Ok(None);
    }
    let mask = [b[at], b[at + 1], b[at + 2], b[at + 3]];
    at += 4;
    let payload = b[at..at + len]
        .iter()
        .enumerate()
        .map(|(i, x)| x ^ mask[i % 4])
        .collect();
    Ok(Some((fin, op, payload, at + len)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accept_key_matches_rfc_6455() {
        assert_eq!(
            accept_key("dGhlIHNhbXBsZSBub25jZQ=="),
            "s3pPLMBiTxaQ9kYGzzhZRbK+xOo="
        );
    }

    fn masked(fin: bool, op: u8, payload: &[u8]) -> Vec<u8> {
        let mask = [0x37, 0xfa, 0x21, 0x3d];
        let mut out = vec![if fin { 0x80 } else { 0 } | op];
        match payload.len() {
            n if n < 126 => out.push(0x80 | n as u8),
            n if n <= 0xFFFF => {
                out.push(0x80 | 126);
                out.extend_from_slice(&(n as u16).to_be_bytes());
            }
            n => {
                out.push(0x80 | 127);
                out.extend_from_slice(&(n as u64).to_be_bytes());
            }
        }
        out.extend_from_slice(&mask);
        out.extend(payload.iter().enumerate().map(|(i, x)| x ^ mask[i % 4]));
        out
    }

    #[test]
    fn reads_masked_frames_split_anywhere() {
        // RFC 6455 §5.7: a masked "Hello".
        let hello = [
            0x81, 0x85, 0x37, 0xfa, 0x21, 0x3d, 0x7f, 0x9f, 0x4d, 0x51, 0x58,
        ];
        let mut bytes = hello.to_vec();
        bytes.extend(masked(true, opcode::PING, b"hi"));
        let long = vec![b'x'; 70_000];
        bytes.extend(masked(false, opcode::TEXT, &long[..300]));
        bytes.extend(masked(true, opcode::CONTINUATION, &long[300..]));
        bytes.extend(masked(true, opcode::CLOSE, &1000u16.to_be_bytes()));
        let want = vec![
            ClientFrame::Text("Hello".into()),
            ClientFrame::Ping(b"hi".to_vec()),
            ClientFrame::Text(String::from_utf8(long).unwrap()),
            ClientFrame::Close(Some(1000)),
        ];
        for step in [1, 7, 1000, bytes.len()] {
            let mut r = FrameReader::default();
            let mut got = Vec::new();
            for chunk in bytes.chunks(step) {
                r.push(chunk);
                while let Some(f) = r.next_frame().unwrap() {
                    got.push(f);
                }
            }
            assert_eq!(got, want, "chunks of {step}");
        }
    }

    #[test]
    fn refuses_what_rfc_6455_forbids() {
        let mut unmasked = vec![0x81, 0x02];
        unmasked.extend_from_slice(b"hi");
        let cases: [(Vec<u8>, u16); 5] = [
            (unmasked, 1002),
            (masked(false, opcode::PING, b""), 1002),
            (masked(true, opcode::CONTINUATION, b"x"), 1002),
            (masked(true, opcode::TEXT, &[0xff, 0xfe]), 1007),
            (
                masked(true, opcode::BINARY, &vec![0; MAX_CLIENT_MESSAGE_BYTES + 1]),
                1009,
            ),
        ];
        for (bytes, code) in cases {
            let mut r = FrameReader::default();
            r.push(&bytes);
            let e = r.next_frame().unwrap_err();
            assert_eq!(e.close_code(), code, "{e}");
        }
    }

    #[test]
    fn frame_headers_use_the_shortest_length_form() {
        for (len, head) in [
            (5usize, 2usize),
            (125, 2),
            (126, 4),
            (65535, 4),
            (65536, 10),
        ] {
            let mut out = Vec::new();
            frame_header(&mut out, opcode::BINARY, len);
            assert_eq!(out.len(), head, "{len}");
            assert_eq!(out[0], 0x82);
        }
    }
}
