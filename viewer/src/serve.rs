//! The viewer process: a running stack's services, read as an outside reader, served to
//! Foxglove over its WebSocket protocol.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use foxglove::{ChannelBuilder, Context, RawChannel, Schema, WebSocketServer};
use monitor::records::{json_channels, EventRow};
use protocol::messages::{ControllerCommand, GateActuation, PlantFault, PlantState, Sample};
use protocol::services::{Clock, MAX_READER_BUFFER, NODE_PLANT};
use runtime::cli::{parse_bind, StackArgs};
use runtime::peers::{NodeTable, PeerState};
use runtime::{LoopEnd, Reader, Stack};

use crate::live::{Live, LiveStats, STATS_TOPIC};

pub use protocol::services::NODE_VIEWER;

/// Serves a running stack live to Foxglove (its WebSocket protocol): the topics of
/// run.mcap with their field names, as JSON, and a statistics topic a few times a second. Off the loop: it
/// reads with the realtime clock's safe overflow, so a slow viewer loses samples (and
/// counts them), never slows the loop. In Foxglove: Open connection → Foxglove WebSocket →
/// the address it prints.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The running stack's domain (`arm run` prints it) [default: --domain's]
    #[arg(value_name = "DOMAIN")]
    pub name: Option<String>,
    #[command(flatten)]
    pub stack: StackArgs,
    /// Where to serve: ADDR:PORT (port 0: any free one, printed). Any address but the
    /// loopback is reachable from the network, and the stream is unauthenticated
    #[arg(long, default_value = "127.0.0.1:8765", value_name = "ADDR:PORT")]
    pub bind: String,
    /// States and commands (1 kHz) forwarded at most this often, Hz; events and the
    /// statistics always
    #[arg(long, default_value_t = 100.0, value_name = "HZ")]
    pub view_rate_hz: f64,
    /// How often the statistics topic is published, Hz
    #[arg(long, default_value_t = 4.0, value_name = "HZ")]
    pub stats_hz: f64,
    /// After the run's end markers, how long to keep serving (the last statistics), s
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub linger_s: f64,
    /// How long to wait for the stack's plant to appear in the domain, s
    #[arg(long, default_value_t = 30.0, value_name = "S")]
    pub wait_s: f64,
}

/// Whether the stack is still there: its plant's node, looked at twice a second.
struct PlantWatch {
    started: Instant,
    looked: Instant,
    seen: bool,
    ended_at: Option<Instant>,
    wait: Duration,
}

/// Once the plant's end marker is in, how long the others' may take.
const END_GRACE: Duration = Duration::from_secs(2);

impl PlantWatch {
    /// None to go on; Some(words) when the view is over without every end marker.
    fn check(&mut self, stack: &Stack, state_ended: bool) -> anyhow::Result<Option<String>> {
        if state_ended {
            let at = *self.ended_at.get_or_insert_with(Instant::now);
            return Ok(
                (at.elapsed() > END_GRACE).then(|| "the plant's run ended; the other end markers did not come".into())
            );
        }
        if self.looked.elapsed() < Duration::from_millis(500) {
            return Ok(None);
        }
        self.looked = Instant::now();
        let alive = matches!(NodeTable::read(stack)?.state(NODE_PLANT), PeerState::Alive);
        if alive {
            self.seen = true;
        } else if self.seen {
            return Ok(Some("the plant left the domain without its end marker".into()));
        } else if self.started.elapsed() > self.wait {
            anyhow::bail!(
                "no plant in domain {} after --wait-s {} s: is the stack running?",
                stack.domain,
                self.wait.as_secs_f64()
            );
        }
        Ok(None)
    }
}

/// The Foxglove channels: run.mcap's topics as JSON ([`json_channels`]), then the statistics.
struct Channels {
    state: Arc<RawChannel>,
    command: Arc<RawChannel>,
    actuation: Arc<RawChannel>,
    events: Arc<RawChannel>,
    stats: Arc<RawChannel>,
}

impl Channels {
    fn new(ctx: &Arc<Context>) -> anyhow::Result<Self> {
        let build = |topic: &str, name: &str, schema: Vec<u8>| {
            ChannelBuilder::new(topic)
                .message_encoding("json")
                .schema(Schema::new(name, "jsonschema", schema))
                .context(ctx)
                .build_raw()
                .with_context(|| format!("advertising {topic}"))
        };
        let [s, c, a, e] = json_channels()?;
        Ok(Self {
            state: build(s.0, s.1, s.2)?,
            command: build(c.0, c.1, c.2)?,
            actuation: build(a.0, a.1, a.2)?,
            events: build(e.0, e.1, e.2)?,
            stats: build(STATS_TOPIC, "ArmViewStats", serde_json::to_vec(&schemars::schema_for!(LiveStats))?)?,
        })
    }

    fn close(&self) {
        for c in [&self.state, &self.command, &self.actuation, &self.events, &self.stats] {
            c.close();
        }
    }
}

/// One message, logged at the wall clock's now (a live connection's time axis).
fn log<T: serde::Serialize>(channel: &RawChannel, msg: &T) -> anyhow::Result<()> {
    channel.log(&serde_json::to_vec(msg)?);
    Ok(())
}

/// The stack's services, read.
struct Readers {
    state: Reader<PlantState>,
    command: Reader<ControllerCommand>,
    actuation: Reader<GateActuation>,
    fault: Reader<PlantFault>,
}

impl Readers {
    fn open(stack: &Stack) -> anyhow::Result<Self> {
        Ok(Self {
            state: stack.reader(MAX_READER_BUFFER)?,
            command: stack.reader(MAX_READER_BUFFER)?,
            actuation: stack.reader(MAX_READER_BUFFER)?,
            fault: stack.reader(64)?,
        })
    }

    fn ended(&self) -> bool {
        self.state.counts().ended && self.command.counts().ended && self.actuation.counts().ended
    }
}

/// The viewer's state between wakes.
struct View {
    readers: Readers,
    channels: Channels,
    live: Live,
    h_s: f64,
    /// Forward a state or command every this many ticks.
    stride: u64,
    last_event_tick: Option<u64>,
    stats_every: Duration,
    stats_at: Instant,
}

impl View {
    /// Drains every reader: each sample into the statistics, and (decimated) to Foxglove.
    fn drain(&mut self) -> anyhow::Result<()> {
        while let Some(s) = self.readers.state.take()? {
            if s.is_end() {
                continue;
            }
            self.live.state(&s);
            self.forward(s.tick, &s, |v| &v.channels.state)?;
        }
        while let Some(c) = self.readers.command.take()? {
            if c.is_end() {
                continue;
            }
            self.live.command(&c);
            self.forward(c.tick, &c, |v| &v.channels.command)?;
        }
        while let Some(a) = self.readers.actuation.take()? {
            if a.is_end() {
                continue;
            }
            self.live.actuation(&a);
            log(&self.channels.actuation, &a)?;
            log(&self.channels.events, &EventRow::of(&a, self.last_event_tick, self.h_s))?;
            self.last_event_tick = Some(a.tick);
        }
        while let Some(f) = self.readers.fault.take()? {
            if !f.is_end() {
                self.live.fault();
            }
        }
        Ok(())
    }

    fn forward<T: serde::Serialize>(
        &mut self,
        tick: u64,
        msg: &T,
        channel: fn(&Self) -> &Arc<RawChannel>,
    ) -> anyhow::Result<()> {
        if tick.is_multiple_of(self.stride) {
            log(channel(self), msg)
        } else {
            self.live.decimated();
            Ok(())
        }
    }

    fn stats(&mut self, clients: u64) -> anyhow::Result<()> {
        let r = &self.readers;
        let counts = [r.state.counts(), r.command.counts(), r.actuation.counts()];
        self.stats_at = Instant::now();
        log(&self.channels.stats, &self.live.snapshot(counts, clients))
    }
}

/// The Foxglove server for `ctx`, behind the door (crate::door) that listens on the
/// address the user gave (`bind`: `host`:`port`); the SDK's server sits on loopback.
/// Returns it and the door's port.
fn serve(
    ctx: &Arc<Context>,
    domain: &str,
    host: &str,
    port: u16,
    bind: &str,
) -> anyhow::Result<(foxglove::WebSocketServerHandle, u16)> {
    let door = std::net::TcpListener::bind((host, port)).with_context(|| format!("serving on {bind}"))?;
    let door_port = door.local_addr().with_context(|| format!("serving on {bind}"))?.port();
    let server = WebSocketServer::new()
        .name(format!("arm {domain}"))
        .bind("127.0.0.1", 0)
        .context(ctx)
        .start_blocking()
        .context("starting the Foxglove server behind the door on 127.0.0.1")?;
    crate::door::open(door, std::net::SocketAddr::from(([127, 0, 0, 1], server.port())))
        .context("starting the viewer's door thread")?;
    Ok((server, door_port))
}

/// Runs the viewer until the run's end markers (or SIGINT/SIGTERM).
pub fn run(args: &Args) -> anyhow::Result<LoopEnd> {
    let domain = args.name.clone().unwrap_or_else(|| args.stack.domain.clone());
    if args.stack.clock != Clock::Realtime {
        anyhow::bail!("--clock stepped: a stepped run's writers wait for every reader, so a live viewer would be a brake on the loop; view realtime runs");
    }
    for (flag, v) in [("--view-rate-hz", args.view_rate_hz), ("--stats-hz", args.stats_hz)] {
        if !(v.is_finite() && v > 0.0 && v <= 1e6) {
            anyhow::bail!("{flag} = {v}: must be a positive number of Hz (up to 1e6)");
        }
    }
    for (flag, v) in [("--linger-s", args.linger_s), ("--wait-s", args.wait_s)] {
        if !(v.is_finite() && (0.0..=3600.0).contains(&v)) {
            anyhow::bail!("{flag} = {v}: must be 0-3600 s");
        }
    }
    let (host, port, exposed) = parse_bind(&args.bind).map_err(anyhow::Error::msg)?;
    let scenario = args.stack.scenario()?;
    let stack = Stack::join(&domain, NODE_VIEWER, Clock::Realtime)?;
    let readers = Readers::open(&stack)?;
    let ctx = Context::new();
    let channels = Channels::new(&ctx)?;
    let (server, door_port) = serve(&ctx, &domain, &host, port, &args.bind)?;
    if exposed {
        runtime::say!("arm view: warning: {host} is reachable from the network, and the stream is unauthenticated");
    }
    runtime::say!(
        "arm view: domain {domain} on ws://{host}:{door_port} (Foxglove: Open connection → Foxglove WebSocket)"
    );
    let stride = ((1.0 / (args.view_rate_hz * scenario.h_s())).round() as u64).max(1);
    let mut view = View {
        readers,
        channels,
        live: Live::new(&scenario),
        h_s: scenario.h_s(),
        stride,
        last_event_tick: None,
        stats_every: Duration::from_secs_f64(1.0 / args.stats_hz),
        stats_at: Instant::now(),
    };
    let mut watch = PlantWatch {
        started: Instant::now(),
        looked: Instant::now(),
        seen: false,
        ended_at: None,
        wait: Duration::from_secs_f64(args.wait_s),
    };
    let end = runtime::react::<anyhow::Error>(&[], Some(Duration::from_millis(10)), || {
        view.drain()?;
        if view.stats_at.elapsed() >= view.stats_every {
            view.stats(server.client_count() as u64)?;
        }
        if view.readers.ended() {
            return Ok(Some(LoopEnd::Finished));
        }
        if let Some(words) = watch.check(&stack, view.readers.state.counts().ended)? {
            runtime::say!("arm view: {words}");
            return Ok(Some(LoopEnd::Finished));
        }
        Ok(None)
    })?;
    // The last statistics, then the topics close and clients see them go.
    view.stats(server.client_count() as u64)?;
    if end == LoopEnd::Finished {
        std::thread::sleep(Duration::from_secs_f64(args.linger_s));
    }
    view.channels.close();
    // The unadvertisements on their way to the clients before the server goes.
    std::thread::sleep(Duration::from_millis(200));
    server.stop().detach_all();
    runtime::say!("arm view: {}", view.summary_words());
    Ok(end)
}

impl View {
    fn summary_words(&self) -> String {
        let r = &self.readers;
        let (s, c, a) = (r.state.counts(), r.command.counts(), r.actuation.counts());
        format!(
            "read {} states, {} commands, {} actuations ({} / {} / {} lost); {} decimated; cpu {:.3} s",
            s.received,
            c.received,
            a.received,
            s.lost,
            c.lost,
            a.lost,
            self.live.snapshot([s, c, a], 0).decimated,
            runtime::cli::cpu_seconds()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bind_address_is_checked_and_a_public_one_is_flagged() {
        assert_eq!(parse_bind("127.0.0.1:8765").unwrap(), ("127.0.0.1".into(), 8765, false));
        assert_eq!(parse_bind("[::1]:0").unwrap(), ("::1".into(), 0, false));
        assert!(parse_bind("0.0.0.0:8765").unwrap().2);
        assert!(parse_bind("8765").is_err());
        assert!(parse_bind("127.0.0.1:http").is_err());
        assert!(parse_bind("localhost:8765").is_err(), "an IP address, so the warning cannot be fooled");
    }
}
