//! The one collection loop, for the twin and the robot alike.
//!
//! A run is a list of shards to write ([`ShardPlan`]); each is written by a [`Station`] (the
//! face, what it can do, and its camera), sample by sample:
//!
//! ```text
//! command (drawn from the seed)  →  Station::reach (bus; settle, or wait until arrived)
//!                                →  Station::capture (camera; the sample)  →  shard writer
//! ```
//!
//! What differs between the twin and the robot lives in their stations; what is the same (the
//! command each sample is given, shard by shard writing, stopping, the manifest, progress,
//! per-stage timings, the Rerun recording in index order) lives here, once. The twin runs several
//! stations, one per worker thread, each made on its thread (a simulation stays where it was
//! loaded); the robot runs its one station on the calling thread (one robot, and a bus that is
//! not `Send`). Either way the main thread records each finished shard in the manifest, so what
//! a run writes does not depend on how many workers made it.

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use facetwin_mjcf::actuators::ACTUATOR_COUNT;
use facetwin_recordings::rerun_log::RerunLogger;
use facetwin_recordings::{Manifest, Sample, ShardInfo, StatusCounts};

use super::in_order::InOrder;
use super::sampler::{SamplerConfig, command_of_sample};
use super::shard_plan::ShardPlan;
use crate::error::{CollectError, Result};

/// Time spent per stage, summed over workers (wall clock, for the summary only).
#[derive(Clone, Copy, Debug, Default)]
pub struct Timings {
    pub settle: Duration,
    pub render: Duration,
    pub observe: Duration,
    pub encode: Duration,
    pub write: Duration,
}

impl Timings {
    fn add(&mut self, o: &Timings) {
        self.settle += o.settle;
        self.render += o.render;
        self.observe += o.observe;
        self.encode += o.encode;
        self.write += o.write;
    }
}

/// What a collection runs on: one face, what it can do, and its camera.
pub trait Station {
    /// What [`Station::reach`] hands to [`Station::capture`] (the command as applied, how the
    /// face got there).
    type Reached;
    /// Brings the face to where shard `k` starts (the neutral face).
    fn start_shard(&mut self, k: u64) -> Result<()>;
    /// Gives the face sample `i`'s `command` and lets it get there: the twin settles, the robot
    /// waits until its actuators arrive (or, for trajectories, both run one observation period).
    fn reach(&mut self, i: u64, command: [f64; ACTUATOR_COUNT]) -> Result<Self::Reached>;
    /// Takes the picture of the reached face and makes sample `i`.
    fn capture(&mut self, i: u64, reached: Self::Reached) -> Result<(Sample, Timings)>;
}

/// Where the stations run.
pub enum Stations<'s, S, M> {
    /// `workers` threads, each with the station `make` builds on it.
    Threads { workers: usize, make: M },
    /// One station, on the calling thread.
    Here(&'s mut S),
}

/// The `make` of [`Stations::Here`], which makes none.
pub type Unmade<S> = fn() -> S;

/// What every sample of a run shares: how its command is drawn, and what it keeps.
pub struct Sampling<'a> {
    pub sampler: &'a SamplerConfig,
    pub vary: &'a [usize],
    pub seed: u64,
    /// The stored samples keep their skin vertices (the stations may make them for the
    /// recording alone).
    pub keep_skin: bool,
}

/// A run's outcome, for the caller's summary.
pub struct Finished {
    pub manifest: Manifest,
    pub counts: StatusCounts,
    pub timings: Timings,
    pub secs: f64,
    pub workers: usize,
    /// Nothing was left to do.
    pub nothing_to_do: bool,
}

enum Msg {
    Sample(Box<Sample>, Timings),
    ShardDone(ShardInfo),
    Failed(CollectError),
}

/// Writes the shards of `plan` into `out` with `stations`; `rerun` gets every sample in index
/// order. A failure stops every worker; the shards finished until then stay recorded.
pub fn run<S, M>(
    plan: ShardPlan,
    out: &Path,
    sampling: &Sampling,
    stations: Stations<'_, S, M>,
    rerun: Option<&RerunLogger>,
) -> Result<Finished>
where
    S: Station,
    M: Fn() -> S + Sync,
{
    let ShardPlan {
        manifest,
        todo,
        todo_samples,
    } = plan;
    let already = manifest.finished_samples();
    let workers = match &stations {
        Stations::Threads { workers, .. } => (*workers).clamp(1, todo.len().max(1)),
        Stations::Here(_) => 1,
    };
    let mut finished = Finished {
        manifest,
        counts: StatusCounts::default(),
        timings: Timings::default(),
        secs: 0.0,
        workers,
        nothing_to_do: todo.is_empty(),
    };
    if todo.is_empty() {
        eprintln!(
            "nothing to do: every shard of this part is finished ({} samples in {})",
            already,
            out.display()
        );
        return Ok(finished);
    }
    if already > 0 {
        eprintln!("resuming: {already} samples already finished, {todo_samples} to go");
    }
    let bar = indicatif::ProgressBar::new(todo_samples);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} samples  {per_sec}  ETA {eta}  {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let manifest_ro = finished.manifest.clone();
    let queue = Queue {
        sampling,
        manifest: &manifest_ro,
        out,
        todo: &todo,
        next: &next,
        stop: &stop,
    };
    // Workers finish samples of different shards at the same time; the recording gets them in
    // index order (sorted timelines in the viewer). Without a recording nothing is held.
    let in_order = InOrder::new(if rerun.is_some() {
        todo.iter()
            .flat_map(|&k| finished.manifest.shard_range(k))
            .collect()
    } else {
        Vec::new()
    });
    let mut rec = Recorder {
        finished: &mut finished,
        out,
        bar: &bar,
        rerun,
        in_order,
        failure: None,
        stop: &stop,
    };
    match stations {
        Stations::Here(station) => queue.work(station, &mut |m| {
            rec.take(m);
            true
        }),
        Stations::Threads { make, .. } => {
            let (tx, rx) = mpsc::sync_channel::<Msg>(256);
            std::thread::scope(|scope| {
                for _ in 0..workers {
                    let (tx, make, queue) = (tx.clone(), &make, &queue);
                    scope.spawn(move || {
                        let mut station = make();
                        queue.work(&mut station, &mut |m| tx.send(m).is_ok());
                    });
                }
                drop(tx);
                for m in rx {
                    rec.take(m);
                }
            });
        }
    }
    bar.finish_and_clear();
    let failure = rec.finish();
    if let Some(e) = failure {
        return Err(CollectError::GenerationStopped {
            out: out.to_path_buf(),
            source: Box::new(e),
        });
    }
    finished.secs = started.elapsed().as_secs_f64();
    Ok(finished)
}

/// The shards left to do, shared by the workers (each takes the next one).
struct Queue<'a> {
    sampling: &'a Sampling<'a>,
    manifest: &'a Manifest,
    out: &'a Path,
    todo: &'a [u64],
    next: &'a AtomicUsize,
    stop: &'a AtomicBool,
}

impl Queue<'_> {
    /// Takes shards until none is left, a stop is asked for, or `emit` is refused.
    fn work<S: Station>(&self, station: &mut S, emit: &mut dyn FnMut(Msg) -> bool) {
        loop {
            if self.stop.load(Ordering::SeqCst) {
                break;
            }
            let j = self.next.fetch_add(1, Ordering::SeqCst);
            let Some(&k) = self.todo.get(j) else { break };
            match self.shard(station, k, emit) {
                Ok(Some(info)) => {
                    if !emit(Msg::ShardDone(info)) {
                        break;
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    emit(Msg::Failed(CollectError::Shard {
                        shard: k,
                        source: Box::new(e),
                    }));
                    break;
                }
            }
        }
    }

    /// Writes shard `k`; `None` when asked to stop.
    fn shard<S: Station>(
        &self,
        station: &mut S,
        k: u64,
        emit: &mut dyn FnMut(Msg) -> bool,
    ) -> Result<Option<ShardInfo>> {
        let s = self.sampling;
        station.start_shard(k)?;
        let mut writer = self.manifest.shard_writer(self.out, k)?;
        for i in self.manifest.shard_range(k) {
            if self.stop.load(Ordering::SeqCst) {
                return Ok(None);
            }
            let command = command_of_sample(s.sampler, s.vary, s.seed, i);
            let reached = station.reach(i, command)?;
            let (mut sample, mut t) = station.capture(i, reached)?;
            // Skin made for the recording alone is not stored.
            let skin_for_rerun = if s.keep_skin {
                None
            } else {
                sample.skin_vertices_m.take()
            };
            let w0 = Instant::now();
            writer.write(&sample)?;
            t.write = w0.elapsed();
            if skin_for_rerun.is_some() {
                sample.skin_vertices_m = skin_for_rerun;
            }
            if !emit(Msg::Sample(Box::new(sample), t)) {
                return Ok(None);
            }
        }
        Ok(Some(writer.finish()?))
    }
}

/// The main thread's side: counts, timings, progress, the manifest, the recording.
struct Recorder<'a> {
    finished: &'a mut Finished,
    out: &'a Path,
    bar: &'a indicatif::ProgressBar,
    rerun: Option<&'a RerunLogger>,
    in_order: InOrder<Box<Sample>>,
    failure: Option<CollectError>,
    stop: &'a AtomicBool,
}

impl Recorder<'_> {
    fn fail(&mut self, e: CollectError) {
        self.failure.get_or_insert(e);
        self.stop.store(true, Ordering::SeqCst);
    }

    fn take(&mut self, msg: Msg) {
        match msg {
            Msg::Sample(s, t) => {
                let counts = &mut self.finished.counts;
                counts.add(s.status);
                self.finished.timings.add(&t);
                self.bar.inc(1);
                if counts.diverged + counts.not_settled > 0 {
                    self.bar.set_message(format!(
                        "{} diverged, {} not settled",
                        counts.diverged, counts.not_settled
                    ));
                }
                if let Some(r) = self.rerun {
                    for s in self.in_order.push(s.index, s) {
                        if let Err(e) = r.log_sample(&s) {
                            self.fail(CollectError::RerunLogging(Box::new(e)));
                        }
                    }
                }
            }
            Msg::ShardDone(info) => {
                if let Err(e) = self.finished.manifest.record_shard(self.out, info) {
                    self.fail(CollectError::RecordShard(Box::new(e)));
                }
            }
            Msg::Failed(e) => self.fail(e),
        }
    }

    /// Logs what the recording still holds (a run cut short records what it finished) and
    /// returns the first failure.
    fn finish(mut self) -> Option<CollectError> {
        if let Some(r) = self.rerun {
            for s in self.in_order.drain() {
                if let Err(e) = r.log_sample(&s) {
                    self.failure
                        .get_or_insert(CollectError::RerunLogging(Box::new(e)));
                    break;
                }
            }
            if let Err(e) = r.flush() {
                self.failure.get_or_insert(e.into());
            }
        }
        self.failure
    }
}
