//! The recording fed to a replay tick by tick, read as it goes: a Palpate recording
//! is in loop order (one writer thread takes every message in the order the loop,
//! the DDS readers and the haptic thread hand them over), so the replay reads ahead
//! only until the `/clock` of [`look_ahead`] ticks later (2 s of the loop, at least
//! 1,000 ticks) and keeps what it has not used yet in one queue per topic. An
//! hour-long recording then replays and verifies in the memory of a few seconds of
//! it, not of the whole file.
//!
//! Named as damage: a message that comes later than the look-ahead (a tick's event,
//! output or haptic answer after the clock of that many ticks beyond it), a tick that
//! goes back on its topic, a tick beyond what the file holds
//! ([`super::check_tick`]), and a second reading that stops where the first pass did
//! not (a file changed or unreadable during the replay). A recording without a clock
//! channel is read whole into the queues.

use super::{check_tick, ReplayError};
use crate::msgs::schema::from_cdr;
use crate::msgs::{HapticAnswer, LoopEvent};
use crate::record::read::{Item, MessageRec, Stream};
use crate::session::Event;
use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::BufReader;

/// How many ticks past the replay's own the feed reads (by the recorded `/clock`)
/// for a loop of step `dt` (s): 2 s of it, at least 1,000 ticks.
pub fn look_ahead(dt: f64) -> u64 {
    ((2.0 / dt).ceil() as u64).max(1000)
}

/// What a channel carries for the replay.
#[derive(Debug, Clone, Copy)]
enum Route {
    Events,
    /// The clock, and the index of its output topic when verifying.
    Clock(Option<usize>),
    /// An output topic, by its index.
    Output(usize),
    /// A tool's haptic answers.
    Haptic(usize),
}

/// The recording's messages, read as the replay needs them.
pub struct Feed {
    stream: Stream<BufReader<File>>,
    path: String,
    names: Vec<String>,
    routes: BTreeMap<u16, (Route, String)>,
    has_clock: bool,
    look_ahead: u64,
    /// Where and why the first pass stopped, if it did.
    scan_stopped: Option<String>,
    /// Per queue (events, outputs, then haptic topics): the latest tick pushed.
    last_pushed: Vec<u64>,
    /// Ticks the file can vouch for (outputs), see [`super::ticks_in_file`].
    most: u64,
    /// Loop events by tick, in recorded order.
    pub events: VecDeque<(u64, Event)>,
    /// Recorded outputs per output topic: (tick, CDR bytes).
    pub outputs: Vec<VecDeque<(u64, Vec<u8>)>>,
    /// Recorded haptic answers per tool, decoded, with their bytes.
    pub haptic: Vec<VecDeque<(HapticAnswer, Vec<u8>)>>,
    /// The latest recorded clock tick read.
    clock_seen: u64,
    /// The greatest tick of an event, the clock or (verifying) an output read.
    pub last_tick: u64,
    eof: bool,
}

impl Feed {
    /// A feed of `path` (a Palpate recording whose channels are `channels`: id and
    /// topic): its loop events, its clock, and with `verify` the output topics
    /// `out_topics` (index = position) and the tools' haptic answer topics.
    #[allow(clippy::too_many_arguments)]
    pub fn open(
        path: &std::path::Path,
        channels: &BTreeMap<u16, String>,
        events_topic: &str,
        clock_topic: &str,
        out_topics: &[String],
        haptic_topics: &[String],
        names: &[String],
        verify: bool,
        most: u64,
        dt: f64,
        scan_stopped: Option<String>,
    ) -> Result<Feed, ReplayError> {
        let mut routes = BTreeMap::new();
        for (id, topic) in channels {
            let route = if topic == events_topic {
                Some(Route::Events)
            } else if topic == clock_topic {
                Some(Route::Clock(
                    verify
                        .then(|| out_topics.iter().position(|t| t == topic))
                        .flatten(),
                ))
            } else if let Some(i) = out_topics.iter().position(|t| t == topic) {
                verify.then_some(Route::Output(i))
            } else if let Some(k) = haptic_topics.iter().position(|t| t == topic) {
                verify.then_some(Route::Haptic(k))
            } else {
                None
            };
            if let Some(r) = route {
                routes.insert(*id, (r, topic.clone()));
            }
        }
        let has_clock = routes.values().any(|(r, _)| matches!(r, Route::Clock(_)));
        Ok(Feed {
            stream: Stream::open(path)?,
            path: path.display().to_string(),
            names: names.to_vec(),
            routes,
            has_clock,
            look_ahead: look_ahead(dt),
            scan_stopped,
            last_pushed: vec![0; 1 + out_topics.len() + haptic_topics.len()],
            most,
            events: VecDeque::new(),
            outputs: vec![VecDeque::new(); out_topics.len()],
            haptic: vec![VecDeque::new(); haptic_topics.len()],
            clock_seen: 0,
            last_tick: 0,
            eof: false,
        })
    }

    /// Reads until every message of `tick` and earlier is in the queues: up to the
    /// clock of `tick + LOOK_AHEAD`, or the end.
    pub fn fill(&mut self, tick: u64) -> Result<(), ReplayError> {
        while !self.eof && (!self.has_clock || self.clock_seen < tick + self.look_ahead) {
            match self.stream.next() {
                None => {
                    self.eof = true;
                    self.check_end()?;
                }
                Some(Item::Message(m)) => self.route(m)?,
                Some(_) => {}
            }
        }
        Ok(())
    }

    /// At the end of the second reading: `Err` if an I/O error stopped it, or it
    /// stopped where the first pass did not.
    fn check_end(&mut self) -> Result<(), ReplayError> {
        crate::record::read::io_result(&mut self.stream, std::path::Path::new(&self.path))?;
        let now = self.stream.stopped().map(str::to_string);
        if now != self.scan_stopped {
            return Err(self.invalid(format!(
                "reading it again for the replay stopped {}, where the first pass stopped {}: was the file changed during the replay?",
                now.as_deref().map_or("at its end".into(), |e| format!("({e})")),
                self.scan_stopped
                    .as_deref()
                    .map_or("at its end".into(), |e| format!("({e})"))
            )));
        }
        Ok(())
    }

    /// Records `tick` as the latest on queue `q`; `Err` when it goes back.
    fn in_order(&mut self, q: usize, tick: u64, what: &str) -> Result<(), ReplayError> {
        let last = self.last_pushed[q];
        if tick < last {
            return Err(self.invalid(format!(
                "{what} has tick {tick} after one of tick {last} on the same topic: the recording is out of order or damaged"
            )));
        }
        self.last_pushed[q] = tick;
        Ok(())
    }

    fn invalid(&self, msg: String) -> ReplayError {
        ReplayError::Invalid {
            path: self.path.clone(),
            msg,
        }
    }

    fn route(&mut self, m: MessageRec) -> Result<(), ReplayError> {
        let Some((route, topic)) = self.routes.get(&m.channel).cloned() else {
            return Ok(());
        };
        let what = format!("the message on {topic} at log time {}", m.log_time);
        match route {
            Route::Events => {
                let e = LoopEvent::from_cdr(&m.data).map_err(|e| {
                    self.invalid(format!("loop event at log time {}: {e}", m.log_time))
                })?;
                // A loop event is recorded when the loop takes it, before the step of
                // its tick writes that tick's clock and wrenches: a file cut between
                // the two (a killed writer, `mcap recover`) holds events of one tick
                // more.
                check_tick(e.tick, self.most + 1, "a loop event", &self.path)?;
                self.in_order(
                    0,
                    e.tick,
                    &format!("the loop event at log time {}", m.log_time),
                )?;
                let ev =
                    Event::from_msg(&e, &self.names).map_err(|e| self.invalid(e.to_string()))?;
                self.last_tick = self.last_tick.max(e.tick);
                self.events.push_back((e.tick, ev));
            }
            Route::Clock(out) => {
                let tick = check_tick(m.sequence as u64, self.most, &what, &self.path)?;
                self.clock_seen = self.clock_seen.max(tick);
                self.last_tick = self.last_tick.max(tick);
                if let Some(i) = out {
                    self.in_order(1 + i, tick, &what)?;
                    self.outputs[i].push_back((tick, m.data));
                }
            }
            Route::Output(i) => {
                let tick = check_tick(m.sequence as u64, self.most, &what, &self.path)?;
                self.in_order(1 + i, tick, &what)?;
                self.last_tick = self.last_tick.max(tick);
                self.outputs[i].push_back((tick, m.data));
            }
            Route::Haptic(k) => {
                let a: HapticAnswer =
                    from_cdr(&m.data).map_err(|e| self.invalid(format!("{what}: {e}")))?;
                check_tick(a.tick, self.most, &what, &self.path)?;
                let q = 1 + self.outputs.len() + k;
                self.in_order(q, a.tick, &what)?;
                self.haptic[k].push_back((a, m.data));
            }
        }
        Ok(())
    }

    /// The loop events of `tick`, in recorded order; `Err` for one of an earlier tick
    /// still waiting (it came later than the look-ahead).
    pub fn events_of(&mut self, tick: u64) -> Result<Vec<Event>, ReplayError> {
        let mut out = Vec::new();
        while let Some((t, _)) = self.events.front() {
            if *t > tick {
                break;
            }
            if *t < tick {
                return Err(self.late("a loop event", *t, tick));
            }
            out.push(self.events.pop_front().expect("front exists").1);
        }
        Ok(out)
    }

    /// The recorded outputs of topic `i` at `tick` (usually one; none where the
    /// recorder decimated it or the topic is not recorded every tick).
    pub fn outputs_of(
        &mut self,
        i: usize,
        tick: u64,
        topic: &str,
    ) -> Result<Vec<Vec<u8>>, ReplayError> {
        let mut out = Vec::new();
        while let Some((t, _)) = self.outputs[i].front() {
            if *t > tick {
                break;
            }
            if *t < tick {
                return Err(self.late(&format!("the message on {topic}"), *t, tick));
            }
            out.push(self.outputs[i].pop_front().expect("front exists").1);
        }
        Ok(out)
    }

    /// The error for a message of tick `t` still waiting at the replay's `tick`: it
    /// was read after the clock of `t` plus the look-ahead.
    pub fn late(&self, what: &str, t: u64, tick: u64) -> ReplayError {
        self.invalid(format!(
            "{what} of tick {t} comes after the clock of tick {} in the file, more than the {} ticks a replay reads ahead (the replay is at tick {tick}): the recording is out of order or damaged",
            t + self.look_ahead,
            self.look_ahead
        ))
    }
}
