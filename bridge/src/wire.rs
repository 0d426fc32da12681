//! What crosses the network link: the channels, their Zenoh keys, the bytes of a
//! message, which side carries which, and the hello that refuses a mismatched peer.
//!
//! **Layout rule.** A message's payload is the sample's `#[repr(C)]` bytes exactly as
//! iceoryx2 holds them in shared memory: native byte order, which is little-endian on
//! every target the bridge builds for (x86-64, aarch64, riscv64; a big-endian build is
//! refused at compile time), no padding (every type has explicit reserved fields, and its
//! size is asserted in `protocol`'s tests). A tick-done event is its event id as 8
//! little-endian bytes. A payload whose length is not its type's is refused and counted;
//! a peer whose type names or sizes differ is refused at the hello, before any sample.

use protocol::messages::{
    BridgeTraffic, ControllerCommand, GateActuation, PlantBus, PlantFault, PlantState, Sample, LINK_CHANNELS,
};
use protocol::services::{NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};
use serde::{Deserialize, Serialize};

#[cfg(target_endian = "big")]
compile_error!("the bridge's wire format is the little-endian repr(C) layout: build it for a little-endian target");

/// One channel of the link; the order is [`LINK_CHANNELS`]'s (and [`BridgeTraffic`]'s arrays).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    State,
    Fault,
    Bus,
    Command,
    Actuation,
    TickDone,
    /// Live trajectory posts (`arm goto` on the plant's host, to the controller).
    Post,
    /// The controller's answers to them (back to the poster, and to a remote monitor).
    Notice,
}

impl Channel {
    pub const ALL: [Channel; 8] = [
        Channel::State,
        Channel::Fault,
        Channel::Bus,
        Channel::Command,
        Channel::Actuation,
        Channel::TickDone,
        Channel::Post,
        Channel::Notice,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    /// The key below `arm/<arm>/`: the publishing process, then what it is.
    pub fn suffix(self) -> &'static str {
        LINK_CHANNELS[self.index()]
    }

    /// The process of the stack that publishes the channel (None: any process, a poster).
    pub fn producer(self) -> Option<&'static str> {
        match self {
            Channel::State | Channel::Fault | Channel::Bus => Some(NODE_PLANT),
            Channel::Command | Channel::Notice => Some(NODE_CONTROLLER),
            Channel::Actuation | Channel::TickDone => Some(NODE_GATE),
            Channel::Post => None,
        }
    }

    pub fn from_suffix(suffix: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.suffix() == suffix)
    }

    /// The iceoryx2 type name and size of the payload ("tick-done" for the event).
    pub fn layout(self) -> (&'static str, usize) {
        fn of<T: Sample>() -> (&'static str, usize) {
            // SAFETY: type_name only returns the #[type_name] string of the derive.
            (unsafe { <T as iceoryx2::prelude::ZeroCopySend>::type_name() }, std::mem::size_of::<T>())
        }
        match self {
            Channel::State => of::<PlantState>(),
            Channel::Fault => of::<PlantFault>(),
            Channel::Bus => of::<PlantBus>(),
            Channel::Command => of::<ControllerCommand>(),
            Channel::Actuation => of::<GateActuation>(),
            Channel::TickDone => ("ArmTickDone", 8),
            Channel::Post => of::<protocol::live::TrajectoryPost>(),
            Channel::Notice => of::<protocol::live::ReferenceNotice>(),
        }
    }

    /// Whether the channel carries end-of-run markers (the three loop streams do; the
    /// fault and bus reports go out before the plant's end marker; tick-done ends with
    /// its last-tick id).
    pub fn has_end(self) -> bool {
        matches!(self, Channel::State | Channel::Command | Channel::Actuation)
    }
}

/// The key of `channel` for the arm `arm`: `arm/<arm>/plant/state` and so on.
pub fn key(arm: &str, channel: Channel) -> String {
    format!("arm/{arm}/{}", channel.suffix())
}

/// The channel of a key of arm `arm`, if it is one.
pub fn channel_of_key(arm: &str, key: &str) -> Option<Channel> {
    key.strip_prefix("arm/")?.strip_prefix(arm)?.strip_prefix('/').and_then(Channel::from_suffix)
}

/// The sample's bytes on the wire.
pub fn to_bytes<T: Sample>(sample: &T) -> &[u8] {
    // SAFETY: T is a Copy #[repr(C)] type without padding (explicit reserved fields; sizes
    // asserted in protocol's tests), so all size_of::<T>() bytes are initialised.
    unsafe { std::slice::from_raw_parts((sample as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// A sample from wire bytes; None when the length is not the type's.
pub fn from_bytes<T: Sample>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != std::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: the length is checked; every field of these types (integers, floats) is
    // valid for any bit pattern; read_unaligned copes with the buffer's alignment.
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// Where the bridge runs, which fixes what it carries each way and which processes of
/// the stack it stands in for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The host with the arm: the plant here; controller, gate and monitor beyond.
    Plant,
    /// The host with the controller, the gate and the monitor; the plant beyond.
    Controller,
    /// The whole loop here; its state, commands, actuations, faults and bus reports go out
    /// to a remote monitor (nothing comes in).
    Publish,
    /// A remote monitor here, fed by a `publish` bridge on the loop's host.
    Observe,
}

impl Side {
    /// Channels read here and put on the link.
    pub fn outgoing(self) -> &'static [Channel] {
        use Channel::*;
        match self {
            Side::Plant => &[State, Fault, Bus, Post],
            Side::Controller => &[Actuation, TickDone, Notice],
            Side::Publish => &[State, Fault, Bus, Command, Actuation, Notice],
            Side::Observe => &[],
        }
    }

    /// Channels taken from the link and written here.
    pub fn incoming(self) -> &'static [Channel] {
        use Channel::*;
        match self {
            Side::Plant => &[Actuation, TickDone, Notice],
            Side::Controller => &[State, Fault, Bus, Post],
            Side::Publish => &[],
            Side::Observe => &[State, Fault, Bus, Command, Actuation, Notice],
        }
    }

    /// The stack's processes beyond the link that this bridge stands in for.
    pub fn carries(self) -> &'static [&'static str] {
        match self {
            Side::Plant => &[NODE_CONTROLLER, NODE_GATE, NODE_MONITOR],
            Side::Controller => &[NODE_PLANT],
            Side::Publish => &[],
            Side::Observe => &[NODE_PLANT, NODE_CONTROLLER, NODE_GATE],
        }
    }

    /// The stack's processes on this host.
    pub fn local(self) -> &'static [&'static str] {
        match self {
            Side::Plant => &[NODE_PLANT],
            Side::Controller => &[NODE_CONTROLLER, NODE_GATE, NODE_MONITOR],
            Side::Publish => &[NODE_PLANT, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR],
            Side::Observe => &[NODE_MONITOR],
        }
    }

    /// The side at the other end of the link.
    pub fn far(self) -> Side {
        match self {
            Side::Plant => Side::Controller,
            Side::Controller => Side::Plant,
            Side::Publish => Side::Observe,
            Side::Observe => Side::Publish,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Side::Plant => "plant",
            Side::Controller => "controller",
            Side::Publish => "publish",
            Side::Observe => "observe",
        }
    }
}

/// What a bridge says about itself when the far one asks (`arm/<arm>/bridge/<side>/hello`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    pub side: Side,
    pub version: String,
    /// Per channel it carries either way: key suffix, type name, size in bytes.
    pub layout: Vec<(String, String, usize)>,
}

impl Hello {
    pub fn of(side: Side) -> Self {
        let mut layout = Vec::new();
        for c in side.outgoing().iter().chain(side.incoming()) {
            let (name, size) = c.layout();
            layout.push((c.suffix().to_owned(), name.to_owned(), size));
        }
        Self { side, version: env!("CARGO_PKG_VERSION").to_owned(), layout }
    }

    /// Why this bridge cannot work with the far one, if it cannot: the far side is not
    /// the one that pairs with ours, or a channel both carry has another type or size.
    pub fn refuses(&self, far: &Hello) -> Option<String> {
        if far.side != self.side.far() {
            return Some(format!(
                "the far bridge runs as --side {}, but a --side {} bridge pairs with --side {}",
                far.side.name(),
                self.side.name(),
                self.side.far().name()
            ));
        }
        for (suffix, name, size) in &self.layout {
            if let Some((_, far_name, far_size)) = far.layout.iter().find(|(s, _, _)| s == suffix) {
                if far_name != name || far_size != size {
                    return Some(format!(
                        "{suffix}: the far bridge carries {far_name} of {far_size} bytes, this one {name} of {size} bytes \
                         (build both hosts from the same version; far {}, here {})",
                        far.version, self.version
                    ));
                }
            }
        }
        None
    }
}

/// The traffic counters of one bridge, shared by its threads.
#[derive(Debug, Default)]
pub struct Counters {
    pub sent_messages: [std::sync::atomic::AtomicU64; 8],
    pub sent_bytes: [std::sync::atomic::AtomicU64; 8],
    pub received_messages: [std::sync::atomic::AtomicU64; 8],
    pub received_bytes: [std::sync::atomic::AtomicU64; 8],
    pub refused: std::sync::atomic::AtomicU64,
}

impl Counters {
    pub fn sent(&self, c: Channel, bytes: usize) {
        use std::sync::atomic::Ordering::Relaxed;
        self.sent_messages[c.index()].fetch_add(1, Relaxed);
        self.sent_bytes[c.index()].fetch_add(bytes as u64, Relaxed);
    }

    pub fn received(&self, c: Channel, bytes: usize) {
        use std::sync::atomic::Ordering::Relaxed;
        self.received_messages[c.index()].fetch_add(1, Relaxed);
        self.received_bytes[c.index()].fetch_add(bytes as u64, Relaxed);
    }

    /// The counts as the sample the monitor reads.
    pub fn snapshot(&self, lease_ms: u64) -> BridgeTraffic {
        use std::sync::atomic::Ordering::Relaxed;
        let load = |a: &[std::sync::atomic::AtomicU64; 8]| std::array::from_fn(|i| a[i].load(Relaxed));
        BridgeTraffic {
            sent_messages: load(&self.sent_messages),
            sent_bytes: load(&self.sent_bytes),
            received_messages: load(&self.received_messages),
            received_bytes: load(&self.received_bytes),
            refused: self.refused.load(Relaxed),
            lease_ms,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip_and_other_arms_are_not_ours() {
        for c in Channel::ALL {
            assert_eq!(channel_of_key("arm7", &key("arm7", c)), Some(c));
            assert_eq!(channel_of_key("arm", &key("arm7", c)), None, "a prefix of another arm's name");
        }
        assert_eq!(key("a", Channel::State), "arm/a/plant/state");
        assert_eq!(key("a", Channel::TickDone), "arm/a/gate/tick-done");
        assert_eq!(channel_of_key("a", "arm/a/plant/other"), None);
    }

    #[test]
    fn samples_cross_as_their_bytes_and_wrong_lengths_are_refused() {
        let s =
            PlantState { seq: 41, tick: 41, t_s: 0.041, q_rad: -0.25, publish_ns: 7, flags: 1, ..Default::default() };
        let bytes = to_bytes(&s);
        assert_eq!(bytes.len(), 152);
        assert_eq!(&bytes[0..8], &41u64.to_le_bytes(), "seq first, little-endian");
        assert_eq!(&bytes[24..32], &(-0.25f64).to_le_bytes());
        assert_eq!(from_bytes::<PlantState>(bytes), Some(s));
        assert_eq!(from_bytes::<PlantState>(&bytes[..151]), None);
        assert_eq!(from_bytes::<GateActuation>(bytes), None, "a state is not an actuation");
    }

    #[test]
    fn each_channel_goes_one_way_between_paired_sides() {
        for side in [Side::Plant, Side::Controller, Side::Publish, Side::Observe] {
            assert_eq!(side.far().far(), side);
            for c in side.outgoing() {
                let here = c.producer().is_none_or(|p| side.local().contains(&p));
                assert!(here, "{side:?} sends {c:?} but its producer is not here");
                assert!(!side.incoming().contains(c), "{side:?} would echo {c:?}");
            }
            for c in side.incoming() {
                assert!(side.far().outgoing().contains(c), "{side:?} waits for {c:?} that its far side never sends");
                let carried = c.producer().is_none_or(|p| side.carries().contains(&p));
                assert!(carried, "{side:?} writes {c:?} without standing in for its producer");
            }
        }
    }

    #[test]
    fn the_hello_refuses_a_wrong_side_or_layout() {
        let plant = Hello::of(Side::Plant);
        let controller = Hello::of(Side::Controller);
        assert_eq!(plant.refuses(&controller), None);
        assert!(plant.refuses(&Hello::of(Side::Plant)).unwrap().contains("pairs with --side controller"));
        let mut other = controller.clone();
        other.layout[0].2 = 104;
        let why = plant.refuses(&other).unwrap();
        assert!(why.contains("gate/actuation") && why.contains("104 bytes"), "{why}");
    }
}
