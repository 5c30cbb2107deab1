//! The Foxglove WebSocket protocol (v1) as the live view speaks it: the server's JSON
//! messages (`serverInfo`, `advertise`, `status`), its binary message-data frames, and the
//! client requests it honours (`subscribe`, `unsubscribe`).

use serde_json::{json, Value};

/// Binary opcode of a server message-data frame.
pub const MESSAGE_DATA: u8 = 0x01;

/// A channel as the server advertises it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Advertised {
    /// Channel id (the SDK context's).
    pub id: u64,
    /// Topic.
    pub topic: String,
    /// Message encoding (`json`, `protobuf`).
    pub encoding: String,
    /// Schema name (`foxglove.PointCloud`, `gvfsafety.safety_state_t`).
    pub schema_name: String,
    /// Schema encoding (`protobuf`, `jsonschema`).
    pub schema_encoding: String,
    /// Schema data as the protocol carries it: base64 for binary schema encodings, else text.
    pub schema: String,
}

impl Advertised {
    /// The advertisement of an SDK channel.
    pub fn of(channel: &foxglove::RawChannel) -> Self {
        let (schema_name, schema_encoding, schema) = match channel.schema() {
            Some(s) => {
                let data = if s.encoding == "protobuf" || s.encoding == "flatbuffer" {
                    let mut out = String::new();
                    crate::bridge::base64(&s.data, &mut out);
                    out
                } else {
                    String::from_utf8_lossy(&s.data).into_owned()
                };
                (s.name.clone(), s.encoding.clone(), data)
            }
            None => (String::new(), String::new(), String::new()),
        };
        Self {
            id: u64::from(channel.id()),
            topic: channel.topic().to_string(),
            encoding: channel.message_encoding().to_string(),
            schema_name,
            schema_encoding,
            schema,
        }
    }
}

/// The `serverInfo` message a client gets first.
pub fn server_info(name: &str, session_id: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {},
        "sessionId": session_id,
    })
    .to_string()
}

/// An `advertise` message for `channels`.
pub fn advertise(channels: &[Advertised]) -> String {
    let list: Vec<Value> = channels
        .iter()
        .map(|c| {
            json!({
                "id": c.id,
                "topic": c.topic,
                "encoding": c.encoding,
                "schemaName": c.schema_name,
                "schemaEncoding": c.schema_encoding,
                "schema": c.schema,
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": list }).to_string()
}

/// Status levels (the protocol's 0, information, is not used).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Warning.
    Warning = 1,
    /// Error.
    Error = 2,
}

/// A `status` message.
pub fn status(level: Level, message: &str) -> String {
    json!({ "op": "status", "level": level as u8, "message": message }).to_string()
}

/// Appends the payload of a message-data frame: opcode, subscription id, log time (ns), data.
pub fn message_data(out: &mut Vec<u8>, subscription_id: u32, log_time_ns: u64, data: &[u8]) {
    out.push(MESSAGE_DATA);
    out.extend_from_slice(&subscription_id.to_le_bytes());
    out.extend_from_slice(&log_time_ns.to_le_bytes());
    out.extend_from_slice(data);
}

/// A client request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// Subscribe: (subscription id, channel id) pairs.
    Subscribe(Vec<(u32, u64)>),
    /// Unsubscribe these subscription ids.
    Unsubscribe(Vec<u32>),
    /// An operation this server does not offer (it advertises no capabilities).
    Unsupported(String),
}

/// Parses a client's text message; the error says what is wrong with it.
pub fn parse_request(text: &str) -> Result<Request, String> {
    let v: Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
    let op = v["op"].as_str().ok_or("no \"op\"")?;
    match op {
        "subscribe" => {
            let subs = v["subscriptions"]
                .as_array()
                .ok_or("subscribe without \"subscriptions\"")?;
            subs.iter()
                .map(|s| {
                    let id = s["id"].as_u64().and_then(|i| u32::try_from(i).ok());
                    let channel = s["channelId"].as_u64();
                    id.zip(channel)
                        .ok_or_else(|| format!("bad subscription {s}"))
                })
                .collect::<Result<_, _>>()
                .map(Request::Subscribe)
        }
        "unsubscribe" => {
            let ids = v["subscriptionIds"]
                .as_array()
                .ok_or("unsubscribe without \"subscriptionIds\"")?;
            ids.iter()
                .map(|i| {
                    i.as_u64()
                        .and_then(|i| u32::try_from(i).ok())
                        .ok_or_else(|| format!("bad subscription id {i}"))
                })
                .collect::<Result<_, _>>()
                .map(Request::Unsubscribe)
        }
        other => Ok(Request::Unsupported(other.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_requests_of_the_protocol() {
        assert_eq!(
            parse_request(
                r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":10},{"id":2,"channelId":20}]}"#
            ),
            Ok(Request::Subscribe(vec![(1, 10), (2, 20)]))
        );
        assert_eq!(
            parse_request(r#"{"op":"unsubscribe","subscriptionIds":[1,2]}"#),
            Ok(Request::Unsubscribe(vec![1, 2]))
        );
        assert_eq!(
            parse_request(r#"{"op":"getParameters","parameterNames":[]}"#),
            Ok(Request::Unsupported("getParameters".into()))
        );
        for bad in [
            "nope",
            r#"{"subscriptions":[]}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":1}]}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":4294967296,"channelId":1}]}"#,
            r#"{"op":"unsubscribe","subscriptionIds":["a"]}"#,
        ] {
            assert!(parse_request(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn message_data_is_little_endian_after_its_opcode() {
        let mut out = Vec::new();
        message_data(&mut out, 7, 0x0102_0304_0506_0708, b"xy");
        assert_eq!(out, [1, 7, 0, 0, 0, 8, 7, 6, 5, 4, 3, 2, 1, b'x', b'y']);
    }
}
