//! ns per controller step, per plant step, per evaluation of each kind of reference
//! (beside the law's step, which includes one), and ms for the whole 20 s Tc = 3 s run.
//! `cargo bench -p sim --bench cores`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use protocol::Scenario;

fn cores(c: &mut Criterion) {
    let s = Scenario::paper();
    let mut ctrl = controller::Controller::new(&s);
    let mut k = 0u64;
    c.bench_function("controller step", |b| {
        b.iter(|| {
            k += 1;
            let t = (k % 20_000) as f64 * 1e-3;
            // Keep θ̂ in its range so the law stays on its usual path.
            if k.is_multiple_of(20_000) {
                ctrl.set_theta_hat(1.0);
            }
            black_box(ctrl.step(black_box(t), black_box(0.3), black_box(-0.2)))
        })
    });
    let moves = protocol::Scenario::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/moves.toml"))
        .unwrap_or_else(|e| panic!("config/moves.toml: {e}"));
    for (name, scenario) in [("reference: sine", &s), ("reference: three moves (5 segments)", &moves)] {
        let r = scenario.trajectory().clone();
        let mut k = 0u64;
        c.bench_function(name, |b| {
            b.iter(|| {
                k += 1;
                black_box(r.at(black_box((k % 25_000) as f64 * 1e-3)))
            })
        });
    }
    let mut arm = plant::Arm::new(&s);
    c.bench_function("plant step (10 RK4 substeps)", |b| {
        b.iter(|| black_box(arm.step(black_box(1.0), 1e-3, black_box(2.0))))
    });
    let mut gate = trigger::Gate::new(&s);
    c.bench_function("gate decide", |b| b.iter(|| black_box(gate.decide(black_box(1.0)))));
    let mut group = c.benchmark_group("reference run");
    group.sample_size(20);
    group.bench_function("20 s Tc = 3 s (20 000 ticks)", |b| b.iter(|| black_box(sim::run(&s, |_| {}))));
    group.finish();
}

criterion_group!(benches, cores);
criterion_main!(benches);
