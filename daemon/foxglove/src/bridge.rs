//! [`Bridge`]: turns LCM messages (channel, bytes, time) into Foxglove channels of one SDK
//! context, whatever its sinks are (the MCAP file of `gvf-tools export-mcap`; the SDK's
//! WebSocket server would show the same topics).

use std::collections::HashMap;
use std::sync::Arc;

use foxglove::messages::{FrameTransforms, PointCloud, SceneUpdate};
use foxglove::{Channel, ChannelBuilder, Context, PartialMetadata, RawChannel, Schema};
use msg_types::{decode_json_into, DecodeError, EgoState, LcmMessage, JSON_SCHEMAS};

use crate::scene::{self, log_time_ns, Rig, VEHICLE_FRAME};
use crate::FoxgloveError;

/// The safety boxes of each `safety_state_t` (`foxglove.SceneUpdate`).
pub const BOXES_TOPIC: &str = "/safety_boxes";
/// The ego body, with each `ego_state_t` (`foxglove.SceneUpdate`).
pub const EGO_TOPIC: &str = "/ego";
/// The frame tree, with each `ego_state_t` (`foxglove.FrameTransforms`).
pub const TF_TOPIC: &str = "/tf";

/// Schema name of the channels that carry what is not a message of ours.
pub const RAW_SCHEMA_NAME: &str = "gvfsafety.raw_lcm_message";
/// JSON Schema of those channels' messages.
pub const RAW_JSON_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"gvfsafety.raw_lcm_message","description":"An LCM message that is not a gvfsafety type (or does not decode), carried as its bytes","type":"object","properties":{"fingerprint":{"type":"string","description":"The first 8 bytes, hex (empty when shorter)"},"note":{"type":"string","description":"Why the message is carried raw"},"bytes":{"type":"integer","description":"Data length"},"data_base64":{"type":"string","contentEncoding":"base64","description":"The data (fingerprint + body), base64"}},"required":["fingerprint","note","bytes","data_base64"]}"#;

/// What [`Bridge::log`] did with one message.
#[derive(Debug, Clone, PartialEq)]
pub enum Logged {
    /// A message of ours, converted; its type name.
    Converted(&'static str),
    /// A fingerprint of ours whose bytes do not decode: carried raw.
    Undecodable(DecodeError),
    /// A foreign fingerprint (or fewer than 8 bytes): carried raw.
    Foreign,
}

/// The channels of one context and the state of the conversion (the ego's dead-reckoned
/// pose). Channels are created on first use; a topic name is the LCM channel's, or
/// `CHANNEL/SENSOR_ID` for point clouds, `CHANNEL/raw` or `CHANNEL/TYPE` when the channel
/// already carries another type.
pub struct Bridge {
    ctx: Arc<Context>,
    rig: Rig,
    clouds: HashMap<(String, String), Channel<PointCloud>>,
    json: HashMap<(String, &'static str), Arc<RawChannel>>,
    raw: HashMap<String, Arc<RawChannel>>,
    taken: HashMap<String, ()>,
    boxes: Channel<SceneUpdate>,
    ego: Channel<SceneUpdate>,
    tf: Channel<FrameTransforms>,
    dead_reckoning: scene::DeadReckoning,
    cloud: msg_types::PointCloud,
    json_buf: String,
}

impl std::fmt::Debug for Bridge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bridge")
            .field("topics", &self.taken.len())
            .finish_non_exhaustive()
    }
}

fn meta(utime_us: i64) -> PartialMetadata {
    PartialMetadata {
        log_time: Some(log_time_ns(utime_us)),
    }
}

impl Bridge {
    /// A bridge logging into `ctx` (whose sinks receive everything), for the vehicle `rig`.
    pub fn new(ctx: &Arc<Context>, rig: Rig) -> Self {
        let boxes = ChannelBuilder::new(BOXES_TOPIC).context(ctx).build();
        let ego = ChannelBuilder::new(EGO_TOPIC).context(ctx).build();
        let tf = ChannelBuilder::new(TF_TOPIC).context(ctx).build();
        let taken = [BOXES_TOPIC, EGO_TOPIC, TF_TOPIC]
            .into_iter()
            .map(|t| (t.to_string(), ()))
            .collect();
        Self {
            ctx: ctx.clone(),
            rig,
            clouds: HashMap::new(),
            json: HashMap::new(),
            raw: HashMap::new(),
            taken,
            boxes,
            ego,
            tf,
            dead_reckoning: scene::DeadReckoning::default(),
            cloud: msg_types::PointCloud::default(),
            json_buf: String::new(),
        }
    }

    /// `base` if no channel has it yet, else `base/suffix`.
    fn claim(&mut self, base: &str, suffix: &str) -> String {
        let topic = if self.taken.contains_key(base) {
            format!("{base}/{suffix}")
        } else {
            base.to_string()
        };
        self.taken.insert(topic.clone(), ());
        topic
    }

    fn json_channel(
        &mut self,
        channel: &str,
        type_name: &'static str,
    ) -> Result<Arc<RawChannel>, FoxgloveError> {
        if let Some(c) = self.json.get(&(channel.to_string(), type_name)) {
            return Ok(c.clone());
        }
        let schema = JSON_SCHEMAS
            .iter()
            .find(|(n, _)| *n == type_name)
            .map(|(_, s)| *s)
            .expect("every generated type has a schema");
        let topic = self.claim(channel, type_name);
        let c = ChannelBuilder::new(topic)
            .context(&self.ctx)
            .schema(Schema::new(type_name, "jsonschema", schema.as_bytes()))
            .message_encoding("json")
            .add_metadata("lcm_channel", channel)
            .build_raw()?;
        self.json
            .insert((channel.to_string(), type_name), c.clone());
        Ok(c)
    }

    fn raw_channel(&mut self, channel: &str) -> Result<Arc<RawChannel>, FoxgloveError> {
        if let Some(c) = self.raw.get(channel) {
            return Ok(c.clone());
        }
        let topic = self.claim(channel, "raw");
        let c = ChannelBuilder::new(topic)
            .context(&self.ctx)
            .schema(Schema::new(
                RAW_SCHEMA_NAME,
                "jsonschema",
                RAW_JSON_SCHEMA.as_bytes(),
            ))
            .message_encoding("json")
            .add_metadata("lcm_channel", channel)
            .build_raw()?;
        self.raw.insert(channel.to_string(), c.clone());
        Ok(c)
    }

    fn cloud_channel(&mut self, channel: &str, sensor_id: &str) -> &Channel<PointCloud> {
        let key = (channel.to_string(), sensor_id.to_string());
        if !self.clouds.contains_key(&key) {
            let topic = self.claim(&format!("{channel}/{sensor_id}"), "point_cloud_t");
            let c = ChannelBuilder::new(topic)
                .context(&self.ctx)
                .add_metadata("lcm_channel", channel)
                .build();
            self.clouds.insert(key.clone(), c);
        }
        &self.clouds[&key]
    }

    /// Converts one LCM message received on `channel` at `utime_us` (µs since the epoch) and
    /// logs it with that time: a `point_cloud_t` as a `foxglove.PointCloud` in the vehicle
    /// frame (a sensor the rig does not configure: in its own frame, named by its id), any
    /// other message of ours as JSON on its channel, plus the boxes of a `safety_state_t` and
    /// the frames and ego body of an `ego_state_t`; anything else raw (base64) with a note.
    pub fn log(
        &mut self,
        channel: &str,
        data: &[u8],
        utime_us: i64,
    ) -> Result<Logged, FoxgloveError> {
        if msg_types::peek_fingerprint(data) == Some(msg_types::PointCloud::FINGERPRINT) {
            let mut cloud = std::mem::take(&mut self.cloud);
            let r = cloud.decode_into(data);
            let logged = match r {
                Ok(()) => {
                    self.log_cloud(channel, &cloud, utime_us);
                    Ok(Logged::Converted(msg_types::PointCloud::TYPE_NAME))
                }
                Err(e) => self.log_raw(channel, data, utime_us, e),
            };
            self.cloud = cloud;
            return logged;
        }
        let mut json = std::mem::take(&mut self.json_buf);
        json.clear();
        let logged = match decode_json_into(data, &mut json) {
            Some(Ok(type_name)) => {
                self.json_channel(channel, type_name)?
                    .log_with_meta(json.as_bytes(), meta(utime_us));
                self.log_scene(type_name, data, utime_us);
                Ok(Logged::Converted(type_name))
            }
            Some(Err(e)) => self.log_raw(channel, data, utime_us, e),
            None => {
                let c = self.raw_channel(channel)?;
                c.log_with_meta(
                    raw_json(data, "not a gvfsafety message type").as_bytes(),
                    meta(utime_us),
                );
                Ok(Logged::Foreign)
            }
        };
        self.json_buf = json;
        logged
    }

    fn log_raw(
        &mut self,
        channel: &str,
        data: &[u8],
        utime_us: i64,
        e: DecodeError,
    ) -> Result<Logged, FoxgloveError> {
        let c = self.raw_channel(channel)?;
        c.log_with_meta(
            raw_json(data, &format!("does not decode: {e}")).as_bytes(),
            meta(utime_us),
        );
        Ok(Logged::Undecodable(e))
    }

    fn log_cloud(&mut self, channel: &str, cloud: &msg_types::PointCloud, utime_us: i64) {
        let iso = self
            .rig
            .vehicle_from_sensor(&cloud.sensor_id, cloud.sensor_kind)
            .copied();
        let mut data = Vec::new();
        scene::pack_points(cloud, iso.as_ref(), &mut data);
        let frame = if iso.is_some() {
            VEHICLE_FRAME
        } else {
            cloud.sensor_id.as_str()
        };
        let msg = scene::point_cloud(utime_us, frame, data);
        self.cloud_channel(channel, &cloud.sensor_id)
            .log_with_meta(&msg, meta(utime_us));
    }

    /// The scene a decoded message adds: boxes for a safety state, frames and the ego body
    /// for an ego state.
    fn log_scene(&mut self, type_name: &str, data: &[u8], utime_us: i64) {
        if type_name == msg_types::SafetyState::TYPE_NAME {
            if let Ok(s) = msg_types::SafetyState::decode(data) {
                self.boxes
                    .log_with_meta(&scene::safety_boxes(&self.rig, &s), meta(utime_us));
            }
        } else if type_name == EgoState::TYPE_NAME {
            if let Ok(ego) = EgoState::decode(data) {
                let pose = self.dead_reckoning.update(&ego);
                self.tf.log_with_meta(
                    &scene::frame_transforms(&self.rig, utime_us, &pose),
                    meta(utime_us),
                );
                self.ego
                    .log_with_meta(&scene::ego_body(&self.rig, utime_us), meta(utime_us));
            }
        }
    }
}

/// The raw-message JSON of `data` with `note`.
fn raw_json(data: &[u8], note: &str) -> String {
    use std::fmt::Write as _;
    let fingerprint = msg_types::peek_fingerprint(data)
        .map(|f| format!("{f:#018x}"))
        .unwrap_or_default();
    let mut out = String::with_capacity(data.len() * 4 / 3 + 128);
    out.push_str("{\"fingerprint\":\"");
    out.push_str(&fingerprint);
    out.push_str("\",\"note\":");
    msg_types::json::string(&mut out, note);
    let _ = write!(out, ",\"bytes\":{},\"data_base64\":\"", data.len());
    base64(data, &mut out);
    out.push_str("\"}");
    out
}

/// Standard base64 with padding (RFC 4648).
pub(crate) fn base64(data: &[u8], out: &mut String) {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    for chunk in data.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(A[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            let mut s = String::new();
            base64(i.as_bytes(), &mut s);
            assert_eq!(s, o);
        }
    }

    #[test]
    fn raw_messages_say_what_they_are() {
        let j = raw_json(b"\x01\x02\x03\x04\x05\x06\x07\x08\x09", "why \"so\"");
        assert_eq!(
            j,
            r#"{"fingerprint":"0x0102030405060708","note":"why \"so\"","bytes":9,"data_base64":"AQIDBAUGBwgJ"}"#
        );
    }
}
