//! What a chain's per-joint services cost in iceoryx2 against one service carrying every
//! joint a sample (issue 36's choice), in one process and one thread, with no control
//! work and no wake-ups: per tick, for N joints,
//!
//! - **per joint**: each joint's `PlantState` loaned, written and sent on the
//!   `arm/plant/state` service of its own domain, and received by one reader there, as a
//!   chain's bus host and controller do for every joint today;
//! - **one service**: one `[PlantState; N]` loaned, written, sent and received.
//!
//! Both with the stack's QoS (the realtime clock's safe overflow, readers' queues up to
//! 2 048 samples, 8 readers, the controller's queue of 256). Figures: ns a tick and ns a
//! joint-tick, the median of 7 repetitions of 20 000 ticks each, after 2 000 warm-up
//! ticks. `cargo bench -p tests --bench transport`.

use std::hint::black_box;
use std::time::Instant;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use protocol::messages::{PlantState, Sample};
use protocol::services::{Clock, LOOP_READER_BUFFER};
use runtime::Stack;

const TICKS: u32 = 20_000;
const WARM_UP: u32 = 2_000;
const REPEATS: usize = 7;

/// One service of payload `T` in one domain, with its writer and one reader.
struct Port<T: std::fmt::Debug + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    _service: PortFactory<ipc::Service, T, ()>,
    _stack: Stack,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Port<T> {
    /// `arm/plant/state`'s service in `domain`, carrying `T`, with the stack's QoS
    /// (`Stack::pubsub_of`, as `Stack::pubsub` opens it for `PlantState`).
    fn open(domain: &str) -> Self {
        let stack = Stack::join(domain, "transport-bench", Clock::Realtime).expect("a bench domain");
        let service = stack
            .pubsub_of::<T>(PlantState::SERVICE, PlantState::LOOP, PlantState::HISTORY, PlantState::PUBLISHERS)
            .expect("the service");
        let publisher = service.publisher_builder().create().expect("a publisher");
        let subscriber = service.subscriber_builder().buffer_size(LOOP_READER_BUFFER).create().expect("a subscriber");
        Self { publisher, subscriber, _service: service, _stack: stack }
    }

    /// One sample through: loan, write, send, receive.
    fn pass(&self, value: T) {
        let slot = self.publisher.loan_uninit().expect("a loan");
        slot.write_payload(value).send().expect("a send");
        let got = self.subscriber.receive().expect("a receive").expect("the sample");
        black_box(*got);
    }
}

/// ns a tick of `tick`, the median of [`REPEATS`].
fn median_ns_per_tick(mut tick: impl FnMut(u32)) -> f64 {
    for k in 0..WARM_UP {
        tick(k);
    }
    let mut runs: Vec<f64> = (0..REPEATS)
        .map(|_| {
            let t = Instant::now();
            for k in 0..TICKS {
                tick(k);
            }
            t.elapsed().as_nanos() as f64 / f64::from(TICKS)
        })
        .collect();
    runs.sort_by(f64::total_cmp);
    runs[REPEATS / 2]
}

fn state(k: u32, joint: usize) -> PlantState {
    PlantState { tick: u64::from(k), q_rad: joint as f64, ..Default::default() }
}

/// (per joint, one service) ns a tick for `N` joints.
fn measure<const N: usize>(tag: &str) -> (f64, f64) {
    let domains: Vec<String> = (0..N).map(|j| format!("bt{tag}{}_{j}", std::process::id())).collect();
    let per_joint = {
        let ports: Vec<Port<PlantState>> = domains.iter().map(|d| Port::open(d)).collect();
        median_ns_per_tick(|k| {
            for (j, p) in ports.iter().enumerate() {
                p.pass(state(k, j));
            }
        })
    };
    let batched = {
        let port = Port::<[PlantState; N]>::open(&domains[0]);
        median_ns_per_tick(|k| port.pass(std::array::from_fn(|j| state(k, j))))
    };
    for d in &domains {
        runtime::remove_domain_files(d);
    }
    (per_joint, batched)
}

fn main() {
    println!("iceoryx2 per tick, one process, one thread: each joint's state on its own service, or all joints' on one");
    println!("{:>6} | {:>22} | {:>22} | {:>8}", "joints", "per joint: ns a tick", "one service: ns a tick", "ratio");
    let rows = [
        (1, measure::<1>("a")),
        (2, measure::<2>("b")),
        (4, measure::<4>("c")),
        (8, measure::<8>("d")),
        (16, measure::<16>("e")),
    ];
    for (n, (per_joint, batched)) in rows {
        println!(
            "{n:>6} | {per_joint:>10.0} ({:>5.0} a joint) | {batched:>10.0} ({:>5.0} a joint) | {:>8.2}",
            per_joint / n as f64,
            batched / n as f64,
            per_joint / batched
        );
    }
}
