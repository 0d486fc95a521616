//! A full CST cycle of the master with two simulated drives over the in-process bus, beside
//! two baselines measured in the same run: the in-process bus carrying the same seven
//! frames (SYNC, four TPDOs, two RPDOs) without any protocol, and the master's own work
//! with the drives' answers prepared in advance.
//!
//!     cargo bench -p nerve-cia402 --bench cycle

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use common::*;
use criterion::{Criterion, criterion_group, criterion_main};
use nerve_can::{CanBus, CanId, Frame, InProcessBus};
use nerve_cia402::codec::{Tpdo1, Tpdo2};
use nerve_cia402::{FrameSink, Master};

/// Discards frames: the master's cost without a bus.
struct Discard(u64);

impl FrameSink for Discard {
    fn send(&mut self, frame: Frame) -> bool {
        self.0 += u64::from(frame.dlc());
        true
    }
}

fn bench(c: &mut Criterion) {
    let mut cell = Cell::new(
        master_params(&[1, 2]),
        vec![drive_config(1), drive_config(2)],
    );
    cell.start().unwrap();
    c.bench_function("master cycle, 2 simulated drives, in-process bus", |b| {
        b.iter(|| {
            let state = cell.cycle_in_place(black_box(&[1.0, -1.0])).unwrap();
            black_box(state.position[0]);
        })
    });

    let bus = InProcessBus::new(64);
    let mut master_end = bus.endpoint();
    let mut drive_ends = [bus.endpoint(), bus.endpoint()];
    let frame = Frame::data(CanId::standard(0x181).unwrap(), &[0; 8]).unwrap();
    c.bench_function("baseline: 7 frames through the in-process bus", |b| {
        b.iter(|| {
            master_end.send(&frame).unwrap();
            for d in &mut drive_ends {
                while d.try_receive().unwrap().is_some() {}
                d.send(&frame).unwrap();
                d.send(&frame).unwrap();
            }
            while master_end.try_receive().unwrap().is_some() {}
            master_end.send(&frame).unwrap();
            master_end.send(&frame).unwrap();
            for d in &mut drive_ends {
                while d.try_receive().unwrap().is_some() {}
            }
        })
    });

    // The master alone: a started master fed the TPDOs it expects.
    let mut master: Master = {
        let mut cell = Cell::new(
            master_params(&[1, 2]),
            vec![drive_config(1), drive_config(2)],
        );
        cell.start().unwrap();
        cell.master
    };
    let answers: Vec<Frame> = [1, 2]
        .into_iter()
        .flat_map(|id| {
            [
                Tpdo1 {
                    statusword: 0x1237,
                    position: 12345,
                    torque: 40,
                }
                .encode(node(id)),
                Tpdo2 { velocity: -678 }.encode(node(id)),
            ]
        })
        .collect();
    let mut sink = Discard(0);
    let mut now = 1_000_000_000u64;
    c.bench_function("baseline: the master's own work per cycle, 2 drives", |b| {
        b.iter(|| {
            now += 1_000_000;
            master.begin_cycle(now, &mut sink).unwrap();
            for f in &answers {
                master.on_frame(now, f);
            }
            let state = master.end_cycle().unwrap();
            black_box(state.velocity[1]);
            master.command(black_box(&[1.0, -1.0]), &mut sink).unwrap();
        })
    });
    black_box(sink.0);
}

criterion_group!(benches, bench);
criterion_main!(benches);
