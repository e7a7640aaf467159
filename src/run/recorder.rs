//! The logger's node: takes in every sample of a run, whatever order they come in, and writes
//! the run folder (trace.csv, weights.csv, run.mcap, then summary.json and figure.png), the same
//! contract as `sim`, plus what only a process-set run has (deadline misses, latency, jitter,
//! missing ticks). No clock and no transport: the logger's runner hands it the samples.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::config::Scenario;
use crate::paper::flags;
use crate::run::figure;
use crate::run::mcap_log::{McapLog, STANDBY_COMMAND_CHANNEL, Stamps};
use crate::run::run_folder;
use crate::run::stats::DurationHistogram;
use crate::run::summary::{ProcessSetSummary, SummaryBuilder};
use crate::run::tick_rows::{AssembledTick, FigureRows, TickAssembler, TickRanges};
use crate::run::trace::TraceWriter;
use crate::run::trace::{CommandSource, TraceRow};
use crate::wire::samples::{self, run_state_name};
use crate::wire::schema::Logged;

/// `summary.json`'s `samples_received` key of the reference samples taken ahead.
const REFERENCE_AHEAD: &str = "reference_ahead";
/// `summary.json`'s `samples_received` key of the standby's commands.
const STANDBY_COMMAND: &str = "standby_command";

/// Rows kept for figure.png (about 1 MB; longer runs are thinned evenly).
const FIGURE_ROWS: usize = 5000;

/// A run folder being written and everything the logger accumulates for its summary.
pub struct Recorder {
    out: PathBuf,
    scenario: Scenario,
    seed: u64,
    lockstep: bool,
    resumed: bool,
    /// The folder's resumes so far, this logger's included (its `run.N.mcap`'s N).
    resumes: u64,
    trace: TraceWriter<BufWriter<File>>,
    weights: BufWriter<File>,
    mcap: McapLog,
    summary: SummaryBuilder,
    figure: FigureRows,
    assembler: TickAssembler,
    period_ns: i64,
    latency: DurationHistogram,
    period_deviation: DurationHistogram,
    compute: DurationHistogram,
    last_pose_stamp: Option<u64>,
    newest_pose: Option<samples::Pose>,
    received: BTreeMap<&'static str, u64>,
    final_state: Option<samples::RunState>,
    deadline_misses: u64,
    undelivered: Undelivered,
}

/// What the rows say of who delivered: the ticks whose reference (`reference_not_received`) or
/// status (`controller_silent`) never came, and whose command the plant applied on each tick
/// (`command_source`). Taken from the rows, so that a resumed logger counts the rows written
/// before its restart too.
#[derive(Debug, Default)]
struct Undelivered {
    reference: TickRanges,
    status: TickRanges,
    sources: [u64; CommandSource::ALL.len()],
}

impl Undelivered {
    fn push(&mut self, row: &TraceRow) {
        if row.flags & flags::REFERENCE_NOT_RECEIVED != 0 {
            self.reference.push(row.tick);
        }
        if row.flags & flags::CONTROLLER_SILENT != 0 {
            self.status.push(row.tick);
        }
        self.sources[usize::from(row.command_source.code())] += 1;
    }

    /// `summary.json`'s `command_sources`: rows by whose command the plant applied.
    fn command_sources(&self) -> BTreeMap<&'static str, u64> {
        CommandSource::ALL
            .iter()
            .zip(self.sources)
            .map(|(source, count)| (source.name(), count))
            .collect()
    }
}

impl Recorder {
    /// Starts writing the run into the folder `out`, which is there already (new, empty, or the
    /// supervisor's with the scenario only); or, `resume`, continues the folder of a logger that
    /// died: its rows so far feed the summary and the figure, its samples go to the next
    /// run.N.mcap.
    pub fn create(
        out: &Path,
        scenario: &Scenario,
        seed: u64,
        lockstep: bool,
        resume: bool,
    ) -> io::Result<Self> {
        let (trace, weights, earlier) = if resume {
            let resumed = run_folder::resume_run(out)?;
            let earlier = resumed.rows.into_iter().zip(resumed.tracked_weights);
            (resumed.trace, resumed.weights, earlier.collect())
        } else {
            // The new files first: a folder that holds an earlier run is refused before
            // anything of it is written over.
            let (trace, weights) = (
                run_folder::trace_writer(out)?,
                run_folder::weights_writer(out)?,
            );
            run_folder::write_scenario(out, scenario, seed)?;
            (trace, weights, Vec::new())
        };
        let mut summary = SummaryBuilder::new(scenario, seed);
        let mut figure = FigureRows::new(FIGURE_ROWS);
        let mut undelivered = Undelivered::default();
        for (row, tracked) in &earlier {
            // The weight extremes of the rows before the restart are not in the folder.
            summary.push(row, None);
            figure.push(row, *tracked);
            undelivered.push(row);
        }
        let period_s = scenario.timing.period_s;
        let (resumes, mcap_path) = run_folder::mcap_path(out, resume);
        Ok(Recorder {
            out: out.to_path_buf(),
            scenario: scenario.clone(),
            seed,
            lockstep,
            resumed: resume,
            resumes,
            trace,
            weights,
            mcap: McapLog::create(&mcap_path, scenario, seed, Stamps::Monotonic)?,
            summary,
            figure,
            assembler: TickAssembler::after_rows(
                &scenario.reference,
                period_s,
                earlier.iter().map(|(row, _)| row.tick),
            ),
            period_ns: (period_s * 1e9).round() as i64,
            latency: DurationHistogram::default(),
            period_deviation: DurationHistogram::default(),
            compute: DurationHistogram::default(),
            last_pose_stamp: None,
            newest_pose: None,
            received: BTreeMap::new(),
            final_state: None,
            deadline_misses: 0,
            undelivered,
        })
    }

    /// One more sample received under `topic` (summary.json's `samples_received`).
    fn count(&mut self, topic: &'static str) {
        *self.received.entry(topic).or_insert(0) += 1;
    }

    /// Counts a sample under its topic (summary.json's `samples_received`) and logs it.
    fn log<S: Logged>(&mut self, sample: &S) -> io::Result<()> {
        self.count(S::SCHEMA.topic);
        self.mcap.write(sample)
    }

    pub fn pose(&mut self, pose: samples::Pose) -> io::Result<()> {
        self.log(&pose)?;
        if self.resumed && self.newest_pose.is_none() {
            // Resumed: what the plant sent before this first pose was sent while this logger
            // was down, and is gone; the rows after it need not wait for those.
            self.assembler.resumed_at(pose.tick);
        }
        self.newest_pose = Some(pose);
        if pose.command_latency_ns > 0 {
            self.latency.record_ns(pose.command_latency_ns);
        }
        self.deadline_misses = self.deadline_misses.max(pose.deadline_misses);
        self.assembler.push_pose(pose);
        Ok(())
    }

    /// Logs `sample`, then gives it to the tick's row (`push`).
    fn log_into_row<S: Logged>(
        &mut self,
        sample: S,
        push: fn(&mut TickAssembler, S),
    ) -> io::Result<()> {
        self.log(&sample)?;
        push(&mut self.assembler, sample);
        Ok(())
    }

    /// A sample of `neuroadaptive/reference`: logged, and given to its row.
    pub fn reference(&mut self, reference: samples::Reference) -> io::Result<()> {
        self.log_into_row(reference, TickAssembler::push_reference)
    }

    /// A sample of `neuroadaptive/reference_ahead`: the same sample as the reference topic's
    /// (which run.mcap logs), taken ahead of its tick so that its row has it even when the
    /// reference process was late; counted under its own topic.
    pub fn reference_ahead(&mut self, reference: samples::Reference) {
        self.count(REFERENCE_AHEAD);
        self.assembler.push_reference(reference);
    }

    pub fn status(&mut self, status: samples::Status) -> io::Result<()> {
        self.log_into_row(status, TickAssembler::push_status)
    }

    pub fn command(&mut self, command: samples::Command) -> io::Result<()> {
        self.log(&command)
    }

    /// A command of the standby's (`neuroadaptive/standby_command`): logged on its own channel,
    /// so that a switch can be looked at; the row has what the plant applied.
    pub fn standby_command(&mut self, command: samples::Command) -> io::Result<()> {
        self.count(STANDBY_COMMAND);
        self.mcap.write_on(STANDBY_COMMAND_CHANNEL, &command)
    }

    pub fn applied(&mut self, applied: samples::Applied) -> io::Result<()> {
        self.log_into_row(applied, TickAssembler::push_applied)
    }

    pub fn run_state(&mut self, state: samples::RunState) -> io::Result<()> {
        self.log(&state)?;
        self.deadline_misses = self.deadline_misses.max(state.deadline_misses);
        if !state.is_running() {
            self.final_state = Some(state);
        }
        Ok(())
    }

    /// Writes the rows that are complete and flushes them: what is written is safe from a kill.
    pub fn write_ready(&mut self) -> io::Result<()> {
        while let Some(tick) = self.assembler.pop_ready() {
            self.record(&tick)?;
        }
        self.trace.flush()?;
        self.weights.flush()
    }

    /// The newest pose taken in (the logger's progress).
    pub fn newest_pose(&self) -> Option<samples::Pose> {
        self.newest_pose
    }

    /// The plant has announced the end of the run.
    pub fn run_ended(&self) -> bool {
        self.final_state.is_some()
    }

    /// Every row up to the plant's last tick is written.
    pub fn all_rows_written(&self) -> bool {
        self.final_state
            .is_some_and(|state| self.assembler.next_tick() > state.last_tick)
    }

    fn record(&mut self, tick: &AssembledTick) -> io::Result<()> {
        self.trace.write(&tick.row)?;
        let tracked_weights = tick.status.map_or([f64::NAN; 3], |s| s.tracked_weights);
        run_folder::write_weights_row(&mut self.weights, tick.row.tick, &tracked_weights)?;
        self.summary
            .push(&tick.row, tick.status.map(|s| (s.weight_min, s.weight_max)));
        if let Some(status) = &tick.status {
            self.summary.push_t_hat(status.t_hat_over_t);
            self.compute.record_ns(status.compute_ns);
        }
        if let (Some(previous), false) = (self.last_pose_stamp, self.lockstep) {
            let deviation =
                (tick.pose.stamp_ns as i64 - previous as i64 - self.period_ns).unsigned_abs();
            self.period_deviation.record_ns(deviation);
        }
        self.last_pose_stamp = Some(tick.pose.stamp_ns);
        self.figure.push(&tick.row, tracked_weights);
        self.undelivered.push(&tick.row);
        Ok(())
    }

    /// Writes the last rows (a status that has not come by now never will), summary.json,
    /// the end of run.mcap and figure.png; returns the folder.
    pub fn finish(mut self, interrupted_by_signal: bool) -> io::Result<PathBuf> {
        let last_tick = self.final_state.map(|s| s.last_tick);
        for tick in self.assembler.finish(last_tick) {
            self.record(&tick)?;
        }
        self.trace.flush()?;
        self.weights.flush()?;
        let run_state = self
            .final_state
            .map_or("unknown", |s| run_state_name(s.state));
        let result = ProcessSetSummary {
            run: self.summary.finish(),
            mode: if self.lockstep {
                "lockstep"
            } else {
                "realtime"
            },
            run_state,
            interrupted: interrupted_by_signal || run_state == "interrupted",
            deadline_misses: self.deadline_misses,
            latency_us: self.latency.percentiles_us(),
            tick_period_deviation_us: self.period_deviation.percentiles_us(),
            controller_compute_us: self.compute.percentiles_us(),
            missing_ticks: self.assembler.missing().count(),
            missing_tick_ranges: self.assembler.missing().ranges().to_vec(),
            reference_not_received_ticks: self.undelivered.reference.count(),
            reference_not_received_ranges: self.undelivered.reference.ranges().to_vec(),
            controller_silent_ranges: self.undelivered.status.ranges().to_vec(),
            command_sources: self.undelivered.command_sources(),
            logger_resumes: self.resumes,
            samples_received: self.received,
        };
        run_folder::write_summary(&self.out, &result)?;
        self.mcap.finish()?;
        let (rows, tracked_weights) = self.figure.into_parts();
        figure::write_figure(
            &self.out.join(run_folder::FIGURE_FILE),
            &self.scenario,
            self.seed,
            &rows,
            &tracked_weights,
        )?;
        Ok(self.out)
    }
}

/// The plant's final word on a run that finished at `last_tick` (the tests' logs end with it).
#[cfg(test)]
pub(crate) fn finished_at(last_tick: u64) -> samples::RunState {
    samples::RunState {
        stamp_ns: 1,
        last_tick,
        ticks_planned: last_tick + 1,
        deadline_misses: 0,
        state: samples::RunPhase::Finished.code(),
        _pad: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper::flags;
    use crate::run::sim::{self, TickSamples};

    /// A temporary folder (kept while the guard lives) with the two run folders to compare:
    /// what the logger wrote, and what `sim` wrote.
    fn logged_and_simulated() -> (tempfile::TempDir, PathBuf, PathBuf) {
        let folder = tempfile::tempdir().unwrap();
        let (logged, simulated) = (folder.path().join("logged"), folder.path().join("sim"));
        for dir in [&logged, &simulated] {
            std::fs::create_dir(dir).unwrap();
        }
        (folder, logged, simulated)
    }

    fn short_scenario() -> Scenario {
        let mut scenario = Scenario::from_toml(
            include_str!("../../configs/paper.toml"),
            Path::new("configs/paper.toml"),
        )
        .unwrap();
        scenario.timing.duration_s = 3.0;
        scenario
    }

    fn ticks_of(scenario: &Scenario, seed: u64) -> Vec<TickSamples> {
        let mut ticks = Vec::new();
        sim::drive(scenario, seed, |tick| ticks.push(*tick));
        ticks
    }

    /// Hands the recorder the samples in batches of `batch` ticks, in the order a real-time
    /// logger drains its topics (every pose of the batch first, the statuses after), writing
    /// what is ready after each batch; `silent` ticks get no status.
    fn record(
        recorder: &mut Recorder,
        ticks: &[TickSamples],
        batch: usize,
        silent: &[u64],
    ) -> io::Result<()> {
        record_without_references(recorder, ticks, batch, silent, &[])
    }

    /// [`record`], the references of the ticks `no_reference` never given.
    fn record_without_references(
        recorder: &mut Recorder,
        ticks: &[TickSamples],
        batch: usize,
        silent: &[u64],
        no_reference: &[u64],
    ) -> io::Result<()> {
        for chunk in ticks.chunks(batch) {
            for t in chunk {
                recorder.pose(t.pose)?;
            }
            for t in chunk.iter().rev() {
                if !no_reference.contains(&t.reference.tick) {
                    recorder.reference(t.reference)?;
                }
                recorder.applied(t.applied)?;
            }
            for t in chunk.iter().filter(|t| !silent.contains(&t.pose.tick)) {
                recorder.command(t.command)?;
                recorder.status(t.status)?;
            }
            recorder.write_ready()?;
        }
        let last = ticks.last().expect("a tick").pose.tick;
        recorder.run_state(finished_at(last))?;
        assert!(recorder.run_ended());
        Ok(())
    }

    #[test]
    fn the_samples_of_the_in_process_loop_make_sims_own_run_folder() {
        let (scenario, seed) = (short_scenario(), 4);
        let (_folder, logged, simulated) = logged_and_simulated();
        let mut recorder = Recorder::create(&logged, &scenario, seed, true, false).unwrap();
        record(&mut recorder, &ticks_of(&scenario, seed), 7, &[]).unwrap();
        assert!(recorder.all_rows_written());
        recorder.finish(false).unwrap();
        run_folder::write_run(&simulated, &scenario, &sim::run(&scenario, seed)).unwrap();
        for file in ["trace.csv", "weights.csv", "scenario.toml"] {
            let read = |dir: &Path| std::fs::read(dir.join(file)).unwrap();
            assert!(
                read(&logged) == read(&simulated),
                "{file} differs from sim's"
            );
        }
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(logged.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["run_state"], "finished");
        assert_eq!(summary["missing_ticks"], 0);
        assert_eq!(summary["samples_received"]["status"], 300);
    }

    #[test]
    fn a_tick_the_controller_never_answered_keeps_its_row_flagged_silent() {
        let (scenario, seed) = (short_scenario(), 4);
        let folder = tempfile::tempdir().unwrap();
        let out = folder.path();
        let ticks = ticks_of(&scenario, seed);
        let mut recorder = Recorder::create(out, &scenario, seed, true, false).unwrap();
        record(&mut recorder, &ticks, 10, &[40, 41]).unwrap();
        recorder.finish(false).unwrap();
        let text = std::fs::read_to_string(out.join("trace.csv")).unwrap();
        let trace: Vec<_> = text
            .lines()
            .skip(1)
            .map(|line| crate::run::trace::parse_row(line).unwrap())
            .collect();
        assert_eq!(
            trace.len(),
            ticks.len(),
            "every tick the plant ran has its row"
        );
        for row in &trace[40..42] {
            assert_ne!(row.flags & flags::CONTROLLER_SILENT, 0);
            assert!(row.p_mean_diag.is_nan());
            // The command column is what the plant applied, the controller's or not.
            assert_eq!(row.command.v, ticks[row.tick as usize].applied.v);
        }
        assert_eq!(trace[42].flags & flags::CONTROLLER_SILENT, 0);
    }

    fn trace_rows(dir: &Path) -> Vec<TraceRow> {
        let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
        text.lines()
            .skip(1)
            .map(|line| crate::run::trace::parse_row(line).unwrap())
            .collect()
    }

    fn summary_of(dir: &Path) -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap()
    }

    #[test]
    fn a_tick_whose_reference_never_came_keeps_its_row_with_the_trajectorys_own_sample() {
        let (scenario, seed) = (short_scenario(), 4);
        let folder = tempfile::tempdir().unwrap();
        let out = folder.path();
        let ticks = ticks_of(&scenario, seed);
        // The reference process slept through ticks 77-84: no reference, so no answer either.
        let gap: Vec<u64> = (77..=84).collect();
        let mut recorder = Recorder::create(out, &scenario, seed, false, false).unwrap();
        record_without_references(&mut recorder, &ticks, 10, &gap, &gap).unwrap();
        recorder.finish(false).unwrap();
        let rows = trace_rows(out);
        assert_eq!(
            rows.len(),
            ticks.len(),
            "every tick the plant ran has its row"
        );
        for (row, tick) in rows.iter().zip(&ticks) {
            let reference_flags = flags::REFERENCE_NOT_RECEIVED | flags::CONTROLLER_SILENT;
            let expected = match gap.contains(&row.tick) {
                true => reference_flags,
                false => 0,
            };
            assert_eq!(row.flags & reference_flags, expected, "tick {}", row.tick);
            // The trajectory's sample is the one the reference process would have sent.
            assert_eq!(row.reference, tick.reference.sample(), "tick {}", row.tick);
        }
        let summary = summary_of(out);
        assert_eq!(summary["missing_ticks"], 0);
        assert_eq!(summary["reference_not_received_ticks"], 8);
        assert_eq!(
            summary["reference_not_received_ranges"],
            serde_json::json!([[77, 84]])
        );
        assert_eq!(
            summary["controller_silent_ranges"],
            serde_json::json!([[77, 84]])
        );
        assert_eq!(summary["flag_counts"]["reference_not_received"], 8);
        assert_eq!(
            summary["command_sources"],
            serde_json::json!({"braked": 0, "controller": 300, "held": 0, "standby": 0})
        );
    }

    #[test]
    fn a_resumed_logger_handed_the_history_writes_the_folder_sim_writes() {
        let (scenario, seed) = (short_scenario(), 4);
        let (_folder, logged, simulated) = logged_and_simulated();
        let ticks = ticks_of(&scenario, seed);
        // The first logger takes in ticks 0-149 and has written the rows up to about 140 when
        // it is killed (dropped unfinished).
        let mut first = Recorder::create(&logged, &scenario, seed, true, false).unwrap();
        for t in &ticks[..150] {
            first.pose(t.pose).unwrap();
            first.reference(t.reference).unwrap();
            first.applied(t.applied).unwrap();
            if t.pose.tick < 140 {
                first.command(t.command).unwrap();
                first.status(t.status).unwrap();
            }
        }
        first.write_ready().unwrap();
        drop(first);
        // Its successor subscribes while ticks 150-179 go out unseen, and is handed the
        // publishers' history: the samples of ticks 80-179, then the rest as they come.
        let mut resumed = Recorder::create(&logged, &scenario, seed, true, true).unwrap();
        record(&mut resumed, &ticks[80..], 25, &[]).unwrap();
        assert!(resumed.all_rows_written());
        resumed.finish(false).unwrap();
        run_folder::write_run(&simulated, &scenario, &sim::run(&scenario, seed)).unwrap();
        for file in ["trace.csv", "weights.csv"] {
            let read = |dir: &Path| std::fs::read(dir.join(file)).unwrap();
            assert!(
                read(&logged) == read(&simulated),
                "{file} differs from sim's"
            );
        }
        let summary = summary_of(&logged);
        assert_eq!(summary["missing_ticks"], 0, "{summary}");
        assert_eq!(summary["logger_resumes"], 1);
    }
}
