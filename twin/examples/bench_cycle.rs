//! Benchmark of a full control cycle (sync write of 32 goals + sync read of 32 nodes' 16-byte
//! block) over a pseudo-terminal against the emulator, versus the wire-time bound at 1 Mbaud.
//!
//! `cargo run --release -p facetwin-twin --example bench_cycle [cycles]`
//!
//! Prints: cycles/s over the pty (host + emulator threads, kernel pty in between), the host
//! thread's CPU time per cycle (our code plus its syscalls), the CPU time of our encode + decode
//! alone (no I/O), and the wire time of the same cycle at 1 Mbaud (8N1, 10 bits per byte, zero
//! return delay), with the ratio our-code / wire time (target <= 5 %).

use std::time::Instant;

use facetwin_mjcf::actuators::ACTUATOR_COUNT;
use facetwin_twin::dxl::control_table as ct;
use facetwin_twin::dxl::framing::Decoder;
use facetwin_twin::dxl::instructions as ins;
use facetwin_twin::emulator::{EmulatorClock, KinematicActuators, spawn_emulator};
use facetwin_twin::port::FdPort;
use facetwin_twin::{Command, FaceBus, SerialBus, SerialBusConfig};

fn thread_cpu_secs() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Bytes on the wire for one cycle: the sync write, the sync read and 32 status replies.
fn wire_bytes(goals: &[i32; ACTUATOR_COUNT]) -> (usize, usize, usize) {
    let ids: Vec<u8> = (1..=ACTUATOR_COUNT as u8).collect();
    let mut b = vec![];
    let recs: Vec<[u8; 4]> = goals.iter().map(|g| g.to_le_bytes()).collect();
    ins::sync_write(
        &mut b,
        ct::GOAL_POSITION.addr,
        4,
        ids.iter().zip(&recs).map(|(&i, r)| (i, &r[..])),
        &mut vec![],
    )
    .unwrap();
    let w = b.len();
    b.clear();
    ins::sync_read(&mut b, ct::CYCLE_READ_ADDR, ct::CYCLE_READ_LEN, &ids).unwrap();
    let r = b.len();
    b.clear();
    for &id in &ids {
        ins::status(&mut b, id, 0, &[0u8; ct::CYCLE_READ_LEN as usize]).unwrap();
    }
    (w, r, b.len())
}

fn main() -> facetwin_twin::Result<()> {
    let cycles: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    let (master, path) = FdPort::open_pty()?;
    let _emu = spawn_emulator(master, KinematicActuators::new(), EmulatorClock::Wall);
    let port = FdPort::open_serial(&path, 1_000_000)?;
    let mut bus = SerialBus::open(port, SerialBusConfig::default())?;

    // Warm up, then a moving face (goals change every cycle, so nothing is cached anywhere).
    for _ in 0..200 {
        bus.step(0.001)?;
    }
    let wall0 = Instant::now();
    let cpu0 = thread_cpu_secs();
    for k in 0..cycles {
        let phase = k as f64 * 1e-3;
        let a: [f64; ACTUATOR_COUNT] =
            std::array::from_fn(|i| 0.5 + 0.4 * (phase + i as f64).sin());
        bus.command(&Command::all(&a))?;
        bus.step(0.001)?;
    }
    let wall = wall0.elapsed().as_secs_f64();
    let cpu = thread_cpu_secs() - cpu0;

    // Our code alone: encode the cycle's packets and decode 32 replies from memory.
    let goals = *bus.goals_steps();
    let ids: Vec<u8> = (1..=ACTUATOR_COUNT as u8).collect();
    let mut replies = vec![];
    for &id in &ids {
        ins::status(&mut replies, id, 0, &[7u8; ct::CYCLE_READ_LEN as usize]).unwrap();
    }
    let n_codec = 200_000u64;
    let (mut tx, mut scratch, mut dec) = (
        Vec::with_capacity(512),
        Vec::with_capacity(512),
        Decoder::new(),
    );
    let mut sink = 0u64;
    let c0 = thread_cpu_secs();
    for k in 0..n_codec {
        tx.clear();
        let recs: [[u8; 4]; ACTUATOR_COUNT] =
            std::array::from_fn(|i| (goals[i] + (k as i32 & 1)).to_le_bytes());
        ins::sync_write(
            &mut tx,
            ct::GOAL_POSITION.addr,
            4,
            ids.iter().zip(&recs).map(|(&i, r)| (i, &r[..])),
            &mut scratch,
        )
        .unwrap();
        ins::sync_read(&mut tx, ct::CYCLE_READ_ADDR, ct::CYCLE_READ_LEN, &ids).unwrap();
        dec.push(&replies);
        while let Some(Ok(p)) = dec.next_packet() {
            sink += u64::from(p.id());
        }
        sink += tx.len() as u64;
    }
    let codec = (thread_cpu_secs() - c0) / n_codec as f64;
    assert!(sink > 0);

    let (w, r, s) = wire_bytes(&goals);
    let bytes = w + r + s;
    let wire = bytes as f64 * 10.0 / 1e6;
    println!(
        "full cycle (sync write 32 goals + sync read 32 x {} bytes), {cycles} cycles over {}",
        ct::CYCLE_READ_LEN,
        path.display()
    );
    println!(
        "  pty:   {:.0} cycles/s, {:.1} us/cycle wall",
        cycles as f64 / wall,
        wall / cycles as f64 * 1e6
    );
    println!(
        "  host thread CPU per cycle (our code + syscalls): {:.1} us",
        cpu / cycles as f64 * 1e6
    );
    println!("  our encode+decode alone per cycle: {:.2} us", codec * 1e6);
    println!(
        "  wire: {w} + {r} + {s} = {bytes} bytes = {:.0} us at 1 Mbaud (8N1) -> bound {:.1} cycles/s",
        wire * 1e6,
        1.0 / wire
    );
    println!(
        "  overhead vs wire time: encode+decode {:.2} %, host thread incl. syscalls {:.2} % (target <= 5 %)",
        codec / wire * 100.0,
        cpu / cycles as f64 / wire * 100.0
    );
    let st = bus.stats();
    println!("  retries {}, line errors {}", st.retries, st.line_errors);
    Ok(())
}
