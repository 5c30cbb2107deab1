//! `gvf_tests`: helpers shared by the gvf-safety integration tests (`tests/it`, one module
//! per area): workspace paths, the project's Python venv and its lcm-gen, the private
//! network-namespace runner (`scripts/netns-run`) including re-running a test inside a
//! fresh namespace, subprocess guards that never leak children, polling with timeouts, and
//! a raw-bytes LCM bus over `gvf_lcm`.
//!
//! NETWORK RULE: LCM `udpm://` runs only inside a private namespace made by the run.
//! [`Bus::new`] refuses to start anywhere else; use [`in_netns`] (or [`netns_command`]).

use std::cell::RefCell;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::rc::Rc;
use std::sync::{mpsc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The workspace checkout (parent of `tests/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

static HEAVY: Mutex<()> = Mutex::new(());

/// Serialises the load-making and the timing-sensitive integration tests (floods of 131k-point
/// clouds; the live closed loop whose recording must replay to the same outputs): the tests of
/// the one test binary run on parallel threads, and a flood beside the live loop delays its
/// receive stamps past tick boundaries.
pub fn heavy() -> MutexGuard<'static, ()> {
    HEAVY.lock().unwrap_or_else(|e| e.into_inner())
}

/// The venv made by `scripts/setup.sh`.
pub fn venv_dir() -> PathBuf {
    workspace_root().join(".venv")
}

/// `.venv/bin/python`; panics with a hint when `scripts/setup.sh` has not run.
pub fn venv_python() -> PathBuf {
    let p = venv_dir().join("bin/python");
    assert!(
        p.exists(),
        "{} is missing: run scripts/setup.sh",
        p.display()
    );
    p
}

/// A program from the venv's `bin/` (e.g. `lcm-gen`).
pub fn venv_bin(name: &str) -> PathBuf {
    let p = venv_dir().join("bin").join(name);
    assert!(
        p.exists(),
        "{} is missing: run scripts/setup.sh",
        p.display()
    );
    p
}

/// A native LCM tool (`lcm-logger`, `lcm-logplayer`, `lcm-gen`): Debian's `/usr/bin/NAME`
/// if installed, else the native binary inside the pip `lcm` package (not the Python
/// wrapper in `.venv/bin`, so that signals reach the tool itself).
pub fn lcm_tool(name: &str) -> PathBuf {
    let sys = Path::new("/usr/bin").join(name);
    if sys.exists() {
        return sys;
    }
    let lib = venv_dir().join("lib");
    if let Ok(rd) = std::fs::read_dir(&lib) {
        for e in rd.flatten() {
            let p = e.path().join("site-packages/bin").join(name);
            if p.exists() {
                return p;
            }
        }
    }
    panic!("{name} not found in /usr/bin or the venv: run scripts/setup.sh");
}

/// Every installed implementation of a native LCM tool: Debian's (LCM 1.3.1) and the pip
/// package's (LCM 1.5.3), those that exist. Interop tests run against each.
pub fn lcm_tool_variants(name: &str) -> Vec<PathBuf> {
    let mut v = Vec::new();
    let sys = Path::new("/usr/bin").join(name);
    if sys.exists() {
        v.push(sys);
    }
    if let Ok(rd) = std::fs::read_dir(venv_dir().join("lib")) {
        for e in rd.flatten() {
            let p = e.path().join("site-packages/bin").join(name);
            if p.exists() {
                v.push(p);
            }
        }
    }
    assert!(
        !v.is_empty(),
        "{name} not found in /usr/bin or the venv: run scripts/setup.sh"
    );
    v
}

/// The `.lcm` definitions of the bus contract (`msg_types/lcm/*.lcm`), sorted.
pub fn lcm_definitions() -> Vec<PathBuf> {
    lcm_files("msg_types/lcm")
}

/// The test-only `.lcm` definitions (`msg_types/lcm_test/*.lcm`, package `gvftest`).
pub fn lcm_test_definitions() -> Vec<PathBuf> {
    lcm_files("msg_types/lcm_test")
}

fn lcm_files(rel: &str) -> Vec<PathBuf> {
    let dir = workspace_root().join(rel);
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "lcm"))
        .collect();
    v.sort();
    v
}

/// Runs the venv's `lcm-gen -p` on `msg_types/lcm/*.lcm` (and the test-only
/// `msg_types/lcm_test/*.lcm`) into `out_dir` and returns the directory to put on
/// `PYTHONPATH` (it holds the packages `gvfsafety` and `gvftest`).
pub fn lcm_gen_python(out_dir: &Path) -> PathBuf {
    std::fs::create_dir_all(out_dir).expect("create lcm-gen output dir");
    let out = Command::new(venv_bin("lcm-gen"))
        .arg("-p")
        .arg("--ppath")
        .arg(out_dir)
        .args(lcm_definitions())
        .args(lcm_test_definitions())
        .output()
        .expect("run lcm-gen");
    assert!(
        out.status.success(),
        "lcm-gen -p failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out_dir.join("gvfsafety/__init__.py").exists(),
        "lcm-gen wrote no gvfsafety package"
    );
    out_dir.to_path_buf()
}

/// A Python command with the venv interpreter and `pythonpath` (from [`lcm_gen_python`]).
pub fn python_command(pythonpath: &Path, script: &Path) -> Command {
    let mut c = Command::new(venv_python());
    c.env("PYTHONPATH", pythonpath)
        .env("PYTHONUNBUFFERED", "1")
        .arg(script);
    c
}

/// `tests/peer/NAME`.
pub fn peer_script(name: &str) -> PathBuf {
    workspace_root().join("tests/peer").join(name)
}

/// A binary of the workspace (e.g. `gvf-safetyd`, `gvf-tools`) from the same target
/// directory and profile as the running test binary (`scripts/test.sh` builds them first
/// with `cargo build --workspace --bins`); panics with that hint when missing.
pub fn workspace_bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current test binary");
    // <target>/<profile>/deps/it-HASH -> <target>/<profile>/NAME
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test binary lives in <target>/<profile>/deps");
    let p = profile_dir.join(name);
    assert!(
        p.exists(),
        "{} is missing: run `cargo build --workspace --bins` (scripts/test.sh does)",
        p.display()
    );
    p
}

/// `LCM_DEFAULT_URL` for reading an event log with no network (`file://`, as fast as
/// possible): usable outside a namespace.
pub fn lcm_file_read_url(log: &Path) -> String {
    format!("file://{}?mode=r&speed=0", log.display())
}

/// The Python peer `tests/peer/lcm_peer.py` with freshly lcm-gen'd classes (in a temp dir
/// removed on drop). Subcommands: `fingerprints`, `encode-check`, `publish`, `subscribe`,
/// `read-log`, `write-log` (see the script's docstring). Messages go to it as JSON lines,
/// see [`peer_message_line`]. `publish`/`subscribe` need a namespace ([`in_netns`]).
pub struct PythonPeer {
    _dir: TempDir,
    /// Directory holding the generated `gvfsafety` and `gvftest` packages.
    pub pythonpath: PathBuf,
}

impl PythonPeer {
    /// Generates the Python LCM bindings with lcm-gen into a fresh temporary directory.
    pub fn new() -> Self {
        let dir = TempDir::new("lcmgen-py");
        let pythonpath = lcm_gen_python(&dir.join("py"));
        PythonPeer {
            _dir: dir,
            pythonpath,
        }
    }

    /// `python lcm_peer.py ARGS...` (not started).
    pub fn command(&self, args: &[&str]) -> Command {
        let mut c = python_command(&self.pythonpath, &peer_script("lcm_peer.py"));
        c.args(args);
        c
    }

    /// Runs the peer to completion (60 s at most) and returns its stdout lines; panics on
    /// failure with its stderr.
    pub fn run(&self, args: &[&str]) -> Vec<String> {
        let out = run_with_timeout(self.command(args), Duration::from_secs(60));
        assert!(
            out.status.success(),
            "lcm_peer.py {args:?} failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout)
            .expect("utf-8")
            .lines()
            .map(str::to_string)
            .collect()
    }
}

impl Default for PythonPeer {
    fn default() -> Self {
        Self::new()
    }
}

/// The short LCM name of a type (`point_cloud_t` for `gvfsafety.point_cloud_t`), as the
/// Python peer names types.
pub fn short_type_name<M: msg_types::LcmMessage>() -> &'static str {
    M::TYPE_NAME.rsplit('.').next().unwrap_or(M::TYPE_NAME)
}

/// One line for `lcm_peer.py publish`: `{"channel":..,"type":..,"fields":{..}}`.
pub fn peer_message_line<M: msg_types::LcmMessage>(channel: &str, msg: &M) -> String {
    let mut s = String::from("{\"channel\":");
    msg_types::json::string(&mut s, channel);
    s.push_str(",\"type\":");
    msg_types::json::string(&mut s, short_type_name::<M>());
    s.push_str(",\"fields\":");
    msg.write_json(&mut s);
    s.push('}');
    s
}

/// True inside a namespace made by `scripts/netns-run`.
pub fn in_private_netns() -> bool {
    std::env::var("GVF_NETNS_INSIDE").is_ok_and(|v| v == "1")
}

/// `program` wrapped in `scripts/netns-run` (a fresh private network namespace with only
/// loopback and `LCM_DEFAULT_URL=udpm://239.255.76.67:7667?ttl=0`). Inside such a namespace
/// already, the program runs directly (in the same namespace).
pub fn netns_command(program: impl AsRef<std::ffi::OsStr>) -> Command {
    if in_private_netns() {
        Command::new(program)
    } else {
        let mut c = Command::new(workspace_root().join("scripts/netns-run"));
        c.arg(program);
        c
    }
}

/// Runs a test body inside its own private network namespace: outside one, re-runs this
/// very test (`--exact`) of the current test binary under `scripts/netns-run` and asserts
/// that it passed; inside, runs `body`. Call as
/// `in_netns(module_path!(), "my_test", || { ... })` from `#[test] fn my_test()`.
pub fn in_netns(module_path: &str, test_fn: &str, body: impl FnOnce()) {
    in_netns_with_url(module_path, test_fn, None, body)
}

/// Like [`in_netns`], with `LCM_DEFAULT_URL` set to `url` inside the namespace (it must be
/// udpm with `ttl=0`, memq or file: `netns-run` checks), e.g. with a `recv_buf_size` for
/// messages that LCM fragments.
pub fn in_netns_with_url(module_path: &str, test_fn: &str, url: Option<&str>, body: impl FnOnce()) {
    if in_private_netns() {
        body();
        return;
    }
    // module_path!() is "it::interop"; libtest names the test "interop::my_test".
    let module = module_path.split_once("::").map(|x| x.1).unwrap_or("");
    let name = if module.is_empty() {
        test_fn.to_string()
    } else {
        format!("{module}::{test_fn}")
    };
    let exe = std::env::current_exe().expect("current test binary");
    let mut cmd = netns_command(&exe);
    cmd.args(["--exact", &name, "--nocapture", "--test-threads=1"])
        .stdin(Stdio::null());
    // netns-run keeps a given LCM_DEFAULT_URL and sets its default otherwise.
    match url {
        Some(url) => cmd.env("LCM_DEFAULT_URL", url),
        None => cmd.env_remove("LCM_DEFAULT_URL"),
    };
    let out = run_with_timeout(cmd, Duration::from_secs(300));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Captured by libtest: shown with --nocapture (the inner run's own figures).
    eprint!("{stderr}");
    assert!(
        out.status.success() && stdout.contains("1 passed"),
        "test {name} inside the private namespace failed ({:?}):\n--- stdout\n{stdout}\n--- stderr\n{stderr}",
        out.status
    );
}

/// Output of a finished command.
pub struct Output {
    /// How the command exited.
    pub status: ExitStatus,
    /// Everything it wrote to stdout.
    pub stdout: Vec<u8>,
    /// Everything it wrote to stderr.
    pub stderr: Vec<u8>,
}

/// Runs `cmd` to completion, killing it (and its process group) after `timeout`.
pub fn run_with_timeout(mut cmd: Command, timeout: Duration) -> Output {
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut g = ChildGuard::spawn(cmd);
    let out_t = g.take_stdout_reader();
    let err_t = g.take_stderr_reader();
    let status = g
        .wait_timeout(timeout)
        .unwrap_or_else(|| panic!("{} timed out after {timeout:?}", g.name));
    Output {
        status,
        stdout: out_t
            .map(|t| t.join().unwrap_or_default())
            .unwrap_or_default(),
        stderr: err_t
            .map(|t| t.join().unwrap_or_default())
            .unwrap_or_default(),
    }
}

/// Records an open-loop simulator log: `TOOLS sim --scenario SCENARIO --seed SEED --duration
/// DURATION_S [EXTRA...] --out PATH` with `tools` a `gvf-tools` binary; panics with its stderr
/// when it fails.
pub fn record_sim_log(
    tools: &Path,
    path: &Path,
    scenario: &str,
    seed: u64,
    duration_s: f64,
    extra: &[&str],
) {
    let mut c = Command::new(tools);
    c.args(["sim", "--scenario", scenario, "--seed", &seed.to_string()])
        .args(["--duration", &duration_s.to_string()])
        .args(extra)
        .arg("--out")
        .arg(path);
    let out = run_with_timeout(c, Duration::from_secs(120));
    assert!(
        out.status.success(),
        "gvf-tools sim: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A child process in its own process group, killed (whole group, SIGKILL) and reaped on
/// drop unless it has already exited.
pub struct ChildGuard {
    /// The running child.
    pub child: Child,
    /// The program it runs, for messages.
    pub name: String,
    exited: Option<ExitStatus>,
}

impl ChildGuard {
    /// Spawns `cmd` as the leader of a new process group.
    pub fn spawn(mut cmd: Command) -> Self {
        use std::os::unix::process::CommandExt;
        let name = format!("{:?}", cmd.get_program());
        cmd.process_group(0);
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        ChildGuard {
            child,
            name,
            exited: None,
        }
    }

    /// The child's process id (also its process group id).
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Sends `sig` to the child's process group.
    pub fn signal(&self, sig: i32) {
        if self.exited.is_none() {
            // SAFETY: plain syscall on our own child's process group.
            unsafe {
                libc::kill(-self.pid(), sig);
            }
        }
    }

    /// Polls for exit up to `timeout`.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        if let Some(s) = self.exited {
            return Some(s);
        }
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.exited = Some(s);
                return Some(s);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Collects stdout on a thread (the child must have been spawned with a piped stdout).
    pub fn take_stdout_reader(&mut self) -> Option<std::thread::JoinHandle<Vec<u8>>> {
        self.child
            .stdout
            .take()
            .map(|s| std::thread::spawn(move || read_all(s)))
    }

    /// Collects stderr on a thread.
    pub fn take_stderr_reader(&mut self) -> Option<std::thread::JoinHandle<Vec<u8>>> {
        self.child
            .stderr
            .take()
            .map(|s| std::thread::spawn(move || read_all(s)))
    }

    /// Streams stdout lines over a channel (for handshakes like a peer printing `READY`).
    pub fn stdout_lines(&mut self) -> mpsc::Receiver<String> {
        let (tx, rx) = mpsc::channel();
        let out = self
            .child
            .stdout
            .take()
            .expect("stdout was piped and not taken");
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        rx
    }
}

fn read_all(mut r: impl Read) -> Vec<u8> {
    let mut v = Vec::new();
    let _ = r.read_to_end(&mut v);
    v
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if self.exited.is_none() {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            self.signal(libc::SIGKILL);
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Waits for a line satisfying `pred` from `lines`, up to `timeout`. Returns the lines seen.
pub fn wait_for_line(
    lines: &mpsc::Receiver<String>,
    timeout: Duration,
    pred: impl Fn(&str) -> bool,
) -> Result<String, Vec<String>> {
    let deadline = Instant::now() + timeout;
    let mut seen = Vec::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match lines.recv_timeout(left) {
            Ok(l) if pred(&l) => return Ok(l),
            Ok(l) => seen.push(l),
            Err(_) => return Err(seen),
        }
    }
}

/// Polls `cond` every `every` until it holds or `timeout` passes; returns whether it held.
pub fn poll_until(timeout: Duration, every: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    loop {
        if cond() {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(every);
    }
}

/// A temporary directory removed on drop (kept when `GVF_KEEP_TMP=1`, for debugging).
pub struct TempDir(PathBuf);

impl TempDir {
    /// Creates a fresh directory `gvf-{tag}-…` under the system temporary directory.
    pub fn new(tag: &str) -> Self {
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
        let p = std::env::temp_dir().join(format!("gvf-{tag}-{}-{n}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&p).expect("create temp dir");
        TempDir(p)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// `p` inside the directory.
    pub fn join(&self, p: impl AsRef<Path>) -> PathBuf {
        self.0.join(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::env::var("GVF_KEEP_TMP")
            .map(|v| v != "1")
            .unwrap_or(true)
        {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Writes `lines` to `path`, one per line.
pub fn write_lines(path: &Path, lines: &[String]) {
    let mut f = std::fs::File::create(path).expect("create file");
    for l in lines {
        writeln!(f, "{l}").expect("write line");
    }
}

// ---------------------------------------------------------------------------------------
// A raw LCM bus (inside a private namespace only)

/// Received (channel, bytes) pairs, in arrival order.
pub type Inbox = Rc<RefCell<Vec<(String, Vec<u8>)>>>;

/// `LCM_DEFAULT_URL` of this process (what `scripts/netns-run` or a test gave it), or liblcm's
/// default when it is unset or empty: the default bus URL of the tests and tools.
pub fn env_lcm_url() -> String {
    std::env::var("LCM_DEFAULT_URL")
        .ok()
        .filter(|u| !u.is_empty())
        .unwrap_or_else(|| gvf_lcm::DEFAULT_URL.to_string())
}

/// An LCM instance publishing and receiving raw bytes.
pub struct Bus {
    lcm: gvf_lcm::Lcm,
    /// Where the handlers put what they receive; moved to [`Bus::inbox`] after each handling.
    received_tx: mpsc::Sender<(String, Vec<u8>)>,
    received_rx: mpsc::Receiver<(String, Vec<u8>)>,
    /// Messages received and not yet taken by the test, as (subscribed channel, payload).
    pub inbox: Inbox,
}

impl Bus {
    /// On [`env_lcm_url`].
    pub fn new() -> Self {
        Self::with_url(&env_lcm_url())
    }

    /// On `url`. Panics outside a private namespace when the URL is udpm (the network rule).
    pub fn with_url(url: &str) -> Self {
        let local = url.starts_with("memq://") || url.starts_with("file://");
        assert!(
            local || (in_private_netns() && url.starts_with("udpm://") && url.contains("ttl=0")),
            "LCM udpm only inside scripts/netns-run ({url:?})"
        );
        let (received_tx, received_rx) = mpsc::channel();
        Bus {
            lcm: gvf_lcm::Lcm::new(url).expect("lcm_create"),
            received_tx,
            received_rx,
            inbox: Rc::default(),
        }
    }

    /// Subscribes to `channel` (an LCM regex); received messages go to [`Bus::inbox`] tagged
    /// with `channel` as given.
    pub fn subscribe(&mut self, channel: &str) {
        let tx = self.received_tx.clone();
        let ch = channel.to_string();
        self.lcm
            .subscribe(channel, move |r| {
                let _ = tx.send((ch.clone(), r.data.to_vec()));
            })
            .expect("lcm subscribe");
    }

    /// Publishes raw bytes on `channel`; panics if LCM fails.
    pub fn publish(&mut self, channel: &str, data: &[u8]) {
        self.lcm.publish(channel, data).expect("lcm publish");
    }

    /// Publishes an encoded LCM message on `channel`; panics if LCM fails.
    pub fn publish_message<M: msg_types::LcmMessage>(&mut self, channel: &str, msg: &M) {
        self.lcm.publish_message(channel, msg).expect("lcm publish");
    }

    /// Handles one message (or times out after `timeout`) and moves what arrived to the inbox.
    fn handle_once(&mut self, timeout: Duration) {
        let _ = self.lcm.handle_timeout(timeout);
        self.inbox.borrow_mut().extend(self.received_rx.try_iter());
    }

    /// Handles messages for up to `timeout` total.
    pub fn handle_for(&mut self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            if left.is_zero() {
                break;
            }
            self.handle_once(left.min(Duration::from_millis(50)));
        }
    }

    /// Handles messages until `n` are in the inbox or `timeout` passes; returns whether `n` arrived.
    pub fn handle_until_count(&mut self, n: usize, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while self.inbox.borrow().len() < n {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            self.handle_once(left.min(Duration::from_millis(50)));
        }
        true
    }

    /// The underlying instance.
    pub fn lcm(&mut self) -> &mut gvf_lcm::Lcm {
        &mut self.lcm
    }
}

impl Default for Bus {
    fn default() -> Self {
        Self::new()
    }
}

/// Lower-case hex of `b`.
pub fn hex(b: &[u8]) -> String {
    use std::fmt::Write as _;
    let mut s = String::with_capacity(b.len() * 2);
    for x in b {
        let _ = write!(s, "{x:02x}");
    }
    s
}

/// Parses lower- or upper-case hex.
pub fn unhex(s: &str) -> Vec<u8> {
    assert!(s.len() & 1 == 0, "odd hex length");
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex digit"))
        .collect()
}
