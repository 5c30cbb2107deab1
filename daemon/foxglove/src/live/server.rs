//! The live view's server thread: LCM messages from the tick through a bounded queue, the
//! same conversion as the MCAP export ([`Bridge`]), and every Foxglove client served over
//! non-blocking sockets. Nothing here can make the tick wait: a full queue drops and counts.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};
use foxglove::{ChannelId, Context, Metadata, RawChannel, Sink, SinkId};

use super::protocol::{self, Advertised, Level, Request};
use super::ws::{self, opcode, ClientFrame, FrameReader};
use msg_types::LcmMessage;

use crate::{Bridge, Rig};

/// Sizes and limits of a live view.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// Where to listen.
    pub addr: SocketAddr,
    /// The LCM channels the feed may carry, indexed by [`LiveFeed::send`]'s `channel`.
    pub channels: Vec<String>,
    /// Events waiting for the server thread beyond which the feed drops.
    pub max_events_in_flight: usize,
    /// Bytes waiting for the server thread beyond which the feed drops.
    pub max_bytes_in_flight: usize,
    /// Bytes waiting to be sent to one client beyond which its messages are dropped.
    pub client_backlog_bytes: usize,
    /// Clients served at once; more are refused.
    pub max_clients: usize,
    /// The server's name in `serverInfo`.
    pub name: String,
}

impl LiveOptions {
    /// The defaults for `addr` and `channels`: 1024 events or 64 MiB in flight, 32 MiB
    /// per client, 8 clients.
    pub fn new(addr: SocketAddr, channels: Vec<String>) -> Self {
        Self {
            addr,
            channels,
            max_events_in_flight: 1024,
            max_bytes_in_flight: 64 << 20,
            client_backlog_bytes: 32 << 20,
            max_clients: 8,
            name: "gvf-safetyd".into(),
        }
    }
}

/// Why the live view did not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address cannot be listened on.
    #[error("cannot listen for Foxglove clients on {addr}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The socket error.
        #[source]
        source: std::io::Error,
    },
    /// The server thread cannot be started.
    #[error("cannot start the Foxglove live view thread")]
    Spawn(#[source] std::io::Error),
}

/// The live view's counters, shared by the feed and the server thread.
#[derive(Debug, Default)]
pub struct LiveCounters {
    /// Messages the feed dropped because the server thread was behind.
    pub queue_dropped: AtomicU64,
    /// Messages not sent to a client because its backlog was full (once per client).
    pub client_dropped: AtomicU64,
    /// Messages sent to clients (once per client).
    pub sent: AtomicU64,
    /// Clients connected now.
    pub clients: AtomicU64,
    /// Clients served since start.
    pub clients_total: AtomicU64,
    /// Clients refused (bad handshake, too many).
    pub clients_refused: AtomicU64,
}

/// A snapshot of [`LiveCounters`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiveStats {
    /// See [`LiveCounters::queue_dropped`].
    pub queue_dropped: u64,
    /// See [`LiveCounters::client_dropped`].
    pub client_dropped: u64,
    /// See [`LiveCounters::sent`].
    pub sent: u64,
    /// See [`LiveCounters::clients`].
    pub clients: u64,
    /// See [`LiveCounters::clients_total`].
    pub clients_total: u64,
    /// See [`LiveCounters::clients_refused`].
    pub clients_refused: u64,
}

impl LiveCounters {
    /// The counters now.
    pub fn snapshot(&self) -> LiveStats {
        let r = |a: &AtomicU64| a.load(Ordering::Relaxed);
        LiveStats {
            queue_dropped: r(&self.queue_dropped),
            client_dropped: r(&self.client_dropped),
            sent: r(&self.sent),
            clients: r(&self.clients),
            clients_total: r(&self.clients_total),
            clients_refused: r(&self.clients_refused),
        }
    }
}

struct Event {
    utime_us: i64,
    channel: usize,
    data: Vec<u8>,
}

/// Messages up to this size are copied into buffers of the small pool, larger ones into the
/// large pool (point clouds).
const SMALL_MAX_BYTES: usize = 16 << 10;
const SMALL_POOL: usize = 256;
const LARGE_POOL: usize = 8;
/// A large buffer grown beyond this is freed instead of kept.
const LARGE_MAX_CAPACITY: usize = 16 << 20;

/// The tick's side of the live view: hands messages to the server thread without waiting
/// and without allocating once its buffer pools are warm.
pub struct LiveFeed {
    tx: Sender<Event>,
    small: Receiver<Vec<u8>>,
    large: Receiver<Vec<u8>>,
    in_flight: Arc<AtomicUsize>,
    max_bytes_in_flight: usize,
    counters: Arc<LiveCounters>,
}

impl std::fmt::Debug for LiveFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveFeed").finish_non_exhaustive()
    }
}

impl LiveFeed {
    /// Hands over `data`, received or published on channel number `channel` at `utime_us`.
    pub fn send(&mut self, utime_us: i64, channel: usize, data: Vec<u8>) {
        let n = data.len();
        if self.in_flight.load(Ordering::Relaxed) + n > self.max_bytes_in_flight {
            self.counters.queue_dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        self.in_flight.fetch_add(n, Ordering::Relaxed);
        let ev = Event {
            utime_us,
            channel,
            data,
        };
        match self.tx.try_send(ev) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.in_flight.fetch_sub(n, Ordering::Relaxed);
                self.counters.queue_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Hands over a copy of `data`, in a buffer from the pools.
    pub fn send_copy(&mut self, utime_us: i64, channel: usize, data: &[u8]) {
        let pool = if data.len() <= SMALL_MAX_BYTES {
            &self.small
        } else {
            &self.large
        };
        let mut buf = pool.try_recv().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(data);
        self.send(utime_us, channel, buf);
    }

    /// The counters.
    pub fn stats(&self) -> LiveStats {
        self.counters.snapshot()
    }
}

/// The server thread's handle: its address, its counters, and the join at the end.
pub struct LiveServer {
    local_addr: SocketAddr,
    counters: Arc<LiveCounters>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("local_addr", &self.local_addr)
            .finish_non_exhaustive()
    }
}

impl LiveServer {
    /// Listens on `options.addr` (bound before this returns, so a bad address fails here)
    /// and starts the server thread for the vehicle `rig`; the returned feed is the tick's.
    pub fn start(rig: Rig, options: LiveOptions) -> Result<(Self, LiveFeed), LiveError> {
        let addr = options.addr;
        let listener =
            TcpListener::bind(addr).map_err(|source| LiveError::Bind { addr, source })?;
        listener
            .set_nonblocking(true)
            .map_err(|source| LiveError::Bind { addr, source })?;
        let local_addr = listener
            .local_addr()
            .map_err(|source| LiveError::Bind { addr, source })?;
        let (tx, rx) = crossbeam_channel::bounded(options.max_events_in_flight);
        let (small_tx, small) = crossbeam_channel::bounded(SMALL_POOL);
        for _ in 0..SMALL_POOL {
            let _ = small_tx.try_send(Vec::with_capacity(SMALL_MAX_BYTES));
        }
        let (large_tx, large) = crossbeam_channel::bounded(LARGE_POOL);
        let in_flight = Arc::new(AtomicUsize::new(0));
        let counters = Arc::new(LiveCounters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let mut server = Server {
            listener,
            options: options.clone(),
            rx,
            small_tx,
            large_tx,
            in_flight: in_flight.clone(),
            counters: counters.clone(),
            stop: stop.clone(),
            clients: Vec::new(),
            advertised: Vec::new(),
            session: format!("{}", std::process::id()),
        };
        let thread = std::thread::Builder::new()
            .name("gvf-foxglove".into())
            .spawn(move || server.run(rig))
            .map_err(LiveError::Spawn)?;
        let feed = LiveFeed {
            tx,
            small,
            large,
            in_flight,
            max_bytes_in_flight: options.max_bytes_in_flight,
            counters: counters.clone(),
        };
        Ok((
            Self {
                local_addr,
                counters,
                stop,
                thread: Some(thread),
            },
            feed,
        ))
    }

    /// The address clients connect to.
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The counters now.
    pub fn stats(&self) -> LiveStats {
        self.counters.snapshot()
    }

    /// Stops the server (clients get a close frame), waiting at most `timeout` for its
    /// thread, and returns the final counters.
    pub fn finish(mut self, timeout: Duration) -> LiveStats {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let deadline = Instant::now() + timeout;
            while !t.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(1));
            }
            if t.is_finished() {
                let _ = t.join();
            }
        }
        self.counters.snapshot()
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// What the SDK context hands the server: channels to advertise and encoded messages.
struct Collector {
    id: SinkId,
    inner: Mutex<Collected>,
}

#[derive(Default)]
struct Collected {
    channels: Vec<Advertised>,
    messages: Vec<(u64, u64, Vec<u8>)>,
}

impl Sink for Collector {
    fn id(&self) -> SinkId {
        self.id
    }

    fn log(
        &self,
        channel: &RawChannel,
        msg: &[u8],
        metadata: &Metadata,
    ) -> Result<(), foxglove::FoxgloveError> {
        let mut c = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        c.messages
            .push((u64::from(channel.id()), metadata.log_time, msg.to_vec()));
        Ok(())
    }

    fn add_channels(&self, channels: &[&Arc<RawChannel>]) -> Option<Vec<ChannelId>> {
        let mut c = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        c.channels
            .extend(channels.iter().map(|ch| Advertised::of(ch)));
        None
    }
}

struct Client {
    stream: TcpStream,
    peer: SocketAddr,
    reader: FrameReader,
    out: Vec<u8>,
    out_at: usize,
    /// (subscription id, channel id).
    subs: Vec<(u32, u64)>,
    /// The connection is gone (hung up, or a socket error).
    gone: bool,
    /// A close frame is queued: since when (the client is dropped once it is written, or
    /// after [`CLOSE_LINGER`]).
    closing: Option<Instant>,
}

impl Client {
    fn backlog(&self) -> usize {
        self.out.len() - self.out_at
    }

    fn text(&mut self, s: &str) {
        ws::frame(&mut self.out, opcode::TEXT, s.as_bytes());
    }

    fn close(&mut self, code: u16) {
        if self.closing.is_none() {
            ws::frame(&mut self.out, opcode::CLOSE, &code.to_be_bytes());
            self.closing = Some(Instant::now());
        }
    }

    fn done(&self) -> bool {
        self.gone
            || self
                .closing
                .is_some_and(|t| self.backlog() == 0 || t.elapsed() > CLOSE_LINGER)
    }

    /// Writes what the socket takes now.
    fn flush(&mut self) {
        while self.out_at < self.out.len() {
            match self.stream.write(&self.out[self.out_at..]) {
                Ok(0) => {
                    self.gone = true;
                    break;
                }
                Ok(n) => self.out_at += n,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => {
                    self.gone = true;
                    self.out_at = self.out.len();
                }
            }
        }
        if self.out_at == self.out.len() {
            self.out.clear();
            self.out_at = 0;
        } else if self.out_at > (1 << 20) && self.out_at * 2 > self.out.len() {
            self.out.drain(..self.out_at);
            self.out_at = 0;
        }
    }

    /// Reads what the client sent and answers it; `advertised` to check subscriptions.
    fn read(&mut self, advertised: &[Advertised]) {
        if self.closing.is_some() || self.gone {
            return;
        }
        let mut buf = [0u8; 4096];
        loop {
            match self.stream.read(&mut buf) {
                Ok(0) => {
                    self.gone = true;
                    return;
                }
                Ok(n) => self.reader.push(&buf[..n]),
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => {
                    self.gone = true;
                    return;
                }
            }
        }
        self.handle_frames(advertised);
    }

    fn handle_frames(&mut self, advertised: &[Advertised]) {
        loop {
            match self.reader.next_frame() {
                Ok(None) => return,
                Ok(Some(ClientFrame::Text(t))) => self.request(&t, advertised),
                Ok(Some(ClientFrame::Binary(_))) => self.text(&protocol::status(
                    Level::Warning,
                    "this server accepts no client-published data",
                )),
                Ok(Some(ClientFrame::Ping(p))) => ws::frame(&mut self.out, opcode::PONG, &p),
                Ok(Some(ClientFrame::Pong)) => {}
                Ok(Some(ClientFrame::Close(_))) => {
                    self.close(1000);
                    return;
                }
                Err(e) => {
                    tracing::debug!(peer = %self.peer, error = %e, "Foxglove client closed for a protocol error");
                    self.close(e.close_code());
                    return;
                }
            }
        }
    }

    fn request(&mut self, text: &str, advertised: &[Advertised]) {
        match protocol::parse_request(text) {
            Ok(Request::Subscribe(subs)) => {
                for (id, channel) in subs {
                    if !advertised.iter().any(|a| a.id == channel) {
                        self.text(&protocol::status(
                            Level::Warning,
                            &format!("subscription {id}: no channel {channel}"),
                        ));
                    } else if self.subs.iter().any(|&(s, _)| s == id) {
                        self.text(&protocol::status(
                            Level::Warning,
                            &format!("subscription id {id} is already in use"),
                        ));
                    } else {
                        self.subs.push((id, channel));
                    }
                }
            }
            Ok(Request::Unsubscribe(ids)) => self.subs.retain(|(s, _)| !ids.contains(s)),
            Ok(Request::Unsupported(op)) => self.text(&protocol::status(
                Level::Warning,
                &format!("operation {op:?} is not supported by this server"),
            )),
            Err(why) => self.text(&protocol::status(
                Level::Error,
                &format!("bad request: {why}"),
            )),
        }
    }
}

struct Server {
    listener: TcpListener,
    options: LiveOptions,
    rx: Receiver<Event>,
    small_tx: Sender<Vec<u8>>,
    large_tx: Sender<Vec<u8>>,
    in_flight: Arc<AtomicUsize>,
    counters: Arc<LiveCounters>,
    stop: Arc<AtomicBool>,
    clients: Vec<Client>,
    advertised: Vec<Advertised>,
    session: String,
}

/// How long the server thread sleeps when it finds no event. It polls rather than blocks on
/// the queue: a thread parked on the queue would have to be woken by the tick's hand-over (a
/// system call on the tick for every message); a sleeping one is not.
const POLL: Duration = Duration::from_millis(5);
/// Most events converted between two rounds of socket service.
const EVENTS_PER_ROUND: usize = 64;
/// How long an opening handshake may take.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);
/// How long a client that is being closed keeps its last frames.
const CLOSE_LINGER: Duration = Duration::from_secs(1);
/// How long the server, stopping, tries to get its close frames out.
const STOP_LINGER: Duration = Duration::from_millis(50);

impl Server {
    fn run(&mut self, rig: Rig) {
        let ctx = Context::new();
        let collector = Arc::new(Collector {
            id: SinkId::next(),
            inner: Mutex::default(),
        });
        ctx.add_sink(collector.clone());
        let mut bridge = Bridge::new(&ctx, rig);
        while !self.stop.load(Ordering::Relaxed) {
            self.accept();
            let mut n = 0;
            let mut idle = false;
            while n < EVENTS_PER_ROUND {
                match self.rx.try_recv() {
                    Ok(ev) => self.convert(&mut bridge, ev),
                    Err(TryRecvError::Empty) => {
                        idle = true;
                        break;
                    }
                    Err(TryRecvError::Disconnected) => {
                        self.stop.store(true, Ordering::Relaxed);
                        break;
                    }
                }
                n += 1;
            }
            self.deliver(&collector);
            for c in &mut self.clients {
                c.read(&self.advertised);
                c.flush();
            }
            self.reap();
            if idle {
                std::thread::sleep(POLL);
            }
        }
        for c in &mut self.clients {
            c.close(1001);
        }
        let deadline = Instant::now() + STOP_LINGER;
        while !self.clients.is_empty() && Instant::now() < deadline {
            for c in &mut self.clients {
                c.flush();
            }
            self.clients.retain(|c| !c.done());
            std::thread::sleep(Duration::from_millis(1));
        }
        self.clients.clear();
        self.counters.clients.store(0, Ordering::Relaxed);
    }

    /// One event through the bridge; its buffer back to its pool. Point clouds are converted
    /// only while a client is connected (the costly part); everything else always, so the
    /// ego's dead reckoning and the channel list stay current.
    fn convert(&mut self, bridge: &mut Bridge, ev: Event) {
        self.in_flight.fetch_sub(ev.data.len(), Ordering::Relaxed);
        let cloud =
            msg_types::peek_fingerprint(&ev.data) == Some(msg_types::PointCloud::FINGERPRINT);
        if !cloud || !self.clients.is_empty() {
            if let Some(name) = self.options.channels.get(ev.channel) {
                if let Err(e) = bridge.log(name, &ev.data, ev.utime_us) {
                    tracing::debug!(error = %e, channel = %name, "live view: message not converted");
                }
            }
        }
        // Buffers go back grown to their pool's size here, so that a copy on the tick never
        // reallocates (the inputs' buffers, sized to their message, join the pools too).
        let mut data = ev.data;
        data.clear();
        if data.capacity() <= SMALL_MAX_BYTES {
            data.reserve(SMALL_MAX_BYTES);
            let _ = self.small_tx.try_send(data);
        } else if data.capacity() <= LARGE_MAX_CAPACITY {
            let _ = self.large_tx.try_send(data);
        }
    }

    /// New channels advertised to every client, converted messages to their subscribers.
    fn deliver(&mut self, collector: &Collector) {
        let got = {
            let mut c = collector.inner.lock().unwrap_or_else(|p| p.into_inner());
            std::mem::take(&mut *c)
        };
        if !got.channels.is_empty() {
            let msg = protocol::advertise(&got.channels);
            for c in &mut self.clients {
                c.text(&msg);
            }
            self.advertised.extend(got.channels);
        }
        let limit = self.options.client_backlog_bytes;
        let mut payload = Vec::new();
        for (channel, log_time, data) in &got.messages {
            for c in self.clients.iter_mut().filter(|c| c.closing.is_none()) {
                for &(sub, _) in c.subs.iter().filter(|&&(_, ch)| ch == *channel) {
                    if c.backlog() + data.len() + 32 > limit {
                        self.counters.client_dropped.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    payload.clear();
                    protocol::message_data(&mut payload, sub, *log_time, data);
                    ws::frame(&mut c.out, opcode::BINARY, &payload);
                    self.counters.sent.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }

    fn accept(&mut self) {
        loop {
            let (stream, peer) = match self.listener.accept() {
                Ok(s) => s,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return,
                Err(e) => {
                    tracing::warn!(error = %e, "live view: accept failed");
                    return;
                }
            };
            if let Some(c) = self.open(stream, peer) {
                self.clients.push(c);
                self.counters.clients_total.fetch_add(1, Ordering::Relaxed);
                self.counters
                    .clients
                    .store(self.clients.len() as u64, Ordering::Relaxed);
            } else {
                self.counters
                    .clients_refused
                    .fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn open(&mut self, mut stream: TcpStream, peer: SocketAddr) -> Option<Client> {
        if self.clients.len() >= self.options.max_clients {
            let _ = stream.write_all(
                b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
            );
            tracing::warn!(%peer, max = self.options.max_clients, "live view: client refused, too many clients");
            return None;
        }
        let setup = stream
            .set_nonblocking(false)
            .and_then(|()| stream.set_read_timeout(Some(HANDSHAKE_TIMEOUT)))
            .and_then(|()| stream.set_write_timeout(Some(HANDSHAKE_TIMEOUT)));
        if setup.is_err() {
            return None;
        }
        let (protocol, rest) = match ws::handshake(&mut stream) {
            Ok(x) => x,
            Err(e) => {
                tracing::warn!(%peer, error = %e, "live view: client refused");
                return None;
            }
        };
        if stream.set_nonblocking(true).is_err() {
            return None;
        }
        let _ = stream.set_nodelay(true);
        tracing::info!(%peer, protocol, "live view: Foxglove client connected");
        let mut c = Client {
            stream,
            peer,
            reader: FrameReader::default(),
            out: Vec::new(),
            out_at: 0,
            subs: Vec::new(),
            gone: false,
            closing: None,
        };
        c.text(&protocol::server_info(&self.options.name, &self.session));
        if !self.advertised.is_empty() {
            c.text(&protocol::advertise(&self.advertised));
        }
        c.reader.push(&rest);
        c.handle_frames(&self.advertised);
        Some(c)
    }

    fn reap(&mut self) {
        let before = self.clients.len();
        self.clients.retain(|c| {
            let done = c.done();
            if done {
                tracing::info!(peer = %c.peer, "live view: Foxglove client gone");
            }
            !done
        });
        if self.clients.len() != before {
            self.counters
                .clients
                .store(self.clients.len() as u64, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::client::Client as TestClient;
    use super::*;
    use msg_types::{AccCommand, SafetyState};

    fn loopback() -> SocketAddr {
        "127.0.0.1:0".parse().unwrap()
    }

    fn rig() -> Rig {
        Rig {
            sensors: Vec::new(),
            geometry: Default::default(),
            zones: Default::default(),
        }
    }

    fn acc(tick: i64) -> Vec<u8> {
        AccCommand {
            utime: 1_000_000 + tick * 50_000,
            tick,
            target_speed_mps: 3.5,
            ..Default::default()
        }
        .encode()
    }

    #[test]
    fn a_subscriber_gets_the_messages_of_its_channel_with_their_log_times() {
        let options = LiveOptions::new(
            loopback(),
            vec!["ACC_COMMAND".into(), "SAFETY_STATE".into()],
        );
        let (server, mut feed) = LiveServer::start(rig(), options).unwrap();
        let (mut c, head) = TestClient::connect(server.local_addr(), "foxglove.sdk.v1").unwrap();
        assert!(head.starts_with("HTTP/1.1 101"), "{head}");
        assert!(
            head.contains("Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n"),
            "{head}"
        );
        assert!(head.contains("s3pPLMBiTxaQ9kYGzzhZRbK+xOo="), "{head}");
        let info = c.next_json().unwrap();
        assert_eq!(info["op"], "serverInfo");
        assert_eq!(info["name"], "gvf-safetyd");
        // The channel exists once its first message went through.
        feed.send_copy(1_000_000, 0, &acc(0));
        let id = c.channel_id("ACC_COMMAND").unwrap();
        c.send_text(&format!(
            r#"{{"op":"subscribe","subscriptions":[{{"id":7,"channelId":{id}}}]}}"#
        ))
        .unwrap();
        // Messages fed before the subscription reached the server are not sent: feed until
        // one arrives.
        let mut tick = 1;
        let got = loop {
            feed.send_copy(1_000_000 + tick * 50_000, 0, &acc(tick));
            tick += 1;
            std::thread::sleep(Duration::from_millis(20));
            c.stream().set_nonblocking(true).unwrap();
            let mut chunk = [0u8; 4096];
            if let Ok(n) = c.stream().read(&mut chunk) {
                c.push(&chunk[..n]);
            }
            c.stream().set_nonblocking(false).unwrap();
            if c.pending().first() == Some(&0x82) {
                break c.next_frame().unwrap();
            }
            assert!(tick < 200, "no message data");
        };
        assert_eq!(got.0, opcode::BINARY);
        let p = got.1;
        assert_eq!(p[0], protocol::MESSAGE_DATA);
        assert_eq!(u32::from_le_bytes(p[1..5].try_into().unwrap()), 7);
        let log_time = u64::from_le_bytes(p[5..13].try_into().unwrap());
        let m: serde_json::Value = serde_json::from_slice(&p[13..]).unwrap();
        let t = m["tick"].as_i64().unwrap();
        assert_eq!(log_time, (1_000_000 + t as u64 * 50_000) * 1000);
        assert_eq!(m["target_speed_mps"], 3.5);
        let stats = server.finish(Duration::from_secs(1));
        assert_eq!((stats.clients_total, stats.queue_dropped), (1, 0));
        assert!(stats.sent >= 1);
    }

    #[test]
    fn bad_clients_are_refused_or_told_and_never_stop_the_server() {
        let mut options = LiveOptions::new(loopback(), vec!["ACC_COMMAND".into()]);
        options.max_clients = 1;
        let (server, _feed) = LiveServer::start(rig(), options).unwrap();
        let addr = server.local_addr();
        // No subprotocol of ours: 400.
        let (_, head) = TestClient::connect(addr, "other.v1").unwrap();
        assert!(head.starts_with("HTTP/1.1 400"), "{head}");
        // The old name of protocol v1 is accepted.
        let (mut c, head) = TestClient::connect(addr, "foxglove.websocket.v1").unwrap();
        assert!(
            head.contains("Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n"),
            "{head}"
        );
        assert_eq!(c.next_json().unwrap()["op"], "serverInfo");
        // One client at a time here: the next is turned away.
        let (_, head) = TestClient::connect(addr, "foxglove.sdk.v1").unwrap();
        assert!(head.starts_with("HTTP/1.1 503"), "{head}");
        // A subscription to a channel that does not exist, and an unsupported operation,
        // are answered with a status.
        c.send_text(r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":999}]}"#)
            .unwrap();
        let m = c.next_op("status").unwrap();
        assert_eq!(
            (m["op"].as_str(), m["level"].as_u64()),
            (Some("status"), Some(1)),
            "{m}"
        );
        c.send_text(r#"{"op":"getParameters","parameterNames":[]}"#)
            .unwrap();
        let m = c.next_op("status").unwrap();
        assert!(
            m["message"].as_str().unwrap().contains("not supported"),
            "{m}"
        );
        c.send_text("{not json").unwrap();
        let m = c.next_op("status").unwrap();
        assert_eq!(m["level"], 2, "{m}");
        // An unmasked frame is a protocol error: close with 1002.
        c.stream().write_all(&[0x81, 0x01, b'x']).unwrap();
        let (op, p) = loop {
            let f = c.next_frame().unwrap();
            if f.0 != opcode::TEXT {
                break f;
            }
        };
        assert_eq!(
            (op, u16::from_be_bytes([p[0], p[1]])),
            (opcode::CLOSE, 1002)
        );
        let stats = server.finish(Duration::from_secs(1));
        assert_eq!(
            (stats.clients_total, stats.clients_refused),
            (1, 2),
            "{stats:?}"
        );
    }

    #[test]
    fn a_full_queue_drops_and_counts_without_waiting() {
        let mut options = LiveOptions::new(loopback(), vec!["SAFETY_STATE".into()]);
        options.max_events_in_flight = 4;
        options.max_bytes_in_flight = 1 << 20;
        let (server, mut feed) = LiveServer::start(rig(), options).unwrap();
        let msg = SafetyState::default().encode();
        let t = Instant::now();
        for i in 0..10_000 {
            feed.send_copy(i, 0, &msg);
        }
        // Ten thousand hand-overs never wait for the server thread.
        assert!(t.elapsed() < Duration::from_secs(2));
        assert!(feed.stats().queue_dropped > 0);
        // A message larger than the bytes allowed in flight is dropped too.
        let before = feed.stats().queue_dropped;
        feed.send(0, 0, vec![0; 2 << 20]);
        assert_eq!(feed.stats().queue_dropped, before + 1);
        server.finish(Duration::from_secs(1));
    }

    #[test]
    fn buffers_come_back_grown_to_their_pool_so_a_copy_never_reallocates() {
        let options = LiveOptions::new(loopback(), vec!["EGO_STATE".into()]);
        let (server, mut feed) = LiveServer::start(rig(), options).unwrap();
        // Inputs handed over as they are (a receive thread's buffers, sized to their message)
        // take the pool's free places, then copies draw on the pool.
        for i in 0..(2 * SMALL_POOL) as i64 {
            feed.send(i, 0, vec![0u8; 40]);
        }
        for i in 0..SMALL_POOL as i64 {
            feed.send_copy(i, 0, &[1u8; 300]);
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        while feed.in_flight.load(Ordering::Relaxed) > 0 {
            assert!(
                Instant::now() < deadline,
                "the server thread never took the events"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(50));
        let mut n = 0;
        while let Ok(b) = feed.small.try_recv() {
            assert!(
                b.is_empty() && b.capacity() >= SMALL_MAX_BYTES,
                "{}",
                b.capacity()
            );
            n += 1;
        }
        assert!(n > 0);
        server.finish(Duration::from_secs(1));
    }

    #[test]
    fn a_client_that_does_not_read_loses_messages_not_the_others() {
        let mut options = LiveOptions::new(loopback(), vec!["SENSOR_POINTS".into()]);
        options.client_backlog_bytes = 256 << 10;
        let (server, mut feed) = LiveServer::start(rig(), options).unwrap();
        let (mut c, _) = TestClient::connect(server.local_addr(), "foxglove.sdk.v1").unwrap();
        c.next_json().unwrap();
        // Raw (foreign) messages of 64 KiB: JSON with base64, about 87 KiB each.
        let foreign = vec![0x55u8; 64 << 10];
        feed.send_copy(0, 0, &foreign);
        let id = c.channel_id("SENSOR_POINTS").unwrap();
        c.send_text(&format!(
            r#"{{"op":"subscribe","subscriptions":[{{"id":1,"channelId":{id}}}]}}"#
        ))
        .unwrap();
        std::thread::sleep(Duration::from_millis(100));
        // The client reads nothing from here on; its socket buffers fill, then its backlog.
        let deadline = Instant::now() + Duration::from_secs(20);
        while server.stats().client_dropped == 0 {
            feed.send_copy(0, 0, &foreign);
            std::thread::sleep(Duration::from_millis(2));
            assert!(Instant::now() < deadline, "{:?}", server.stats());
        }
        assert_eq!(feed.stats().queue_dropped, 0);
        drop(c);
        server.finish(Duration::from_secs(1));
    }
}
