//! RustDDS's discovery database forgets the topic data of a reader that has gone
//! (vendor/README.md, the vendored RustDDS's fix 4): a subscriber that comes and goes
//! on one of the server's topics, as RViz or Foxglove does all session long, used to
//! leave an entry behind per visit in the database's table of topics (the topic
//! stays, the server's writer keeps it), and the server's heap grew by it for as long
//! as it ran (docs/bench/soak*). Two RustDDS participants in one process on the
//! loopback interface: one keeps a writer on a topic, the other makes a reader on it
//! and drops it, twelve times; the first must then know the topic from no more
//! sources than it had with one reader.
//!
//! And the server's memory does not grow with participants that come and go (fixes
//! 4, 5 and 14): discovery's topic caches keep announcements only until they are
//! taken and a little while after (they used to keep up to 4,096 per topic, taken or
//! not), and its readers forget an instance and its key once it is disposed and taken
//! (they used to keep every participant, reader and writer ever seen, and the key of
//! every endpoint ever disposed of). A global allocator keeps the allocations made
//! while visitors come and go for 20 s, and counts those still live after 20 s more
//! of visitors.
//!
//! And a reader that matches a reliable writer late costs nothing per sample the
//! writer wrote before it (fix 12).

use ros2_client::dds::rustdds::{
    no_key, policy, DomainParticipant, DomainParticipantBuilder, DomainParticipantStatusEvent,
    QosPolicies, QosPolicyBuilder, RTPSEntity, StatusEvented, Topic, TopicKind, GUID,
};
use std::collections::HashSet;
use std::sync::atomic::Ordering;
use std::sync::Mutex;
use std::time::{Duration, Instant};

mod common;

use common::counting::{self, Counting, LIVE, PEAK};

/// One process-wide heap, and one domain's traffic: the tests run one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

#[global_allocator]
static GLOBAL: Counting = Counting;

const TOPIC: &str = "palpate_discovery_db_probe";

fn participant(domain: u16) -> DomainParticipant {
    DomainParticipantBuilder::new(domain)
        .with_only_networks([std::net::IpAddr::from([127, 0, 0, 1])])
        .build()
        .expect("a loopback DDS participant")
}

/// `TOPIC` on the participant.
fn probe_topic(p: &DomainParticipant, qos: &QosPolicies) -> Topic {
    p.create_topic(TOPIC.into(), "palpate::Probe".into(), qos, TopicKind::NoKey)
        .unwrap()
}

/// The server's side: a participant with a writer on `TOPIC`, which keeps the topic
/// (and its entry in the discovery database) for as long as it lives.
fn server_with_writer(
    domain: u16,
    qos: &QosPolicies,
) -> (DomainParticipant, no_key::DataWriterCdr<u32>) {
    let server = participant(domain);
    let topic = probe_topic(&server, qos);
    let writer = server
        .create_publisher(qos)
        .unwrap()
        .create_datawriter_no_key_cdr::<u32>(&topic, None)
        .unwrap();
    (server, writer)
}

/// The number of sources the participant knows `TOPIC` from.
fn sources(p: &DomainParticipant) -> usize {
    p.discovered_topics()
        .iter()
        .filter(|t| t.topic_data.name == TOPIC)
        .count()
}

/// Whether the participant knows a reader of `TOPIC` on another participant.
fn has_remote_reader(p: &DomainParticipant) -> bool {
    p.discovered_readers()
        .iter()
        .any(|r| r.subscription_topic_data.topic_name() == TOPIC)
}

/// Whether the participant knows the remote reader `guid`.
fn knows_reader(p: &DomainParticipant, guid: GUID) -> bool {
    p.discovered_readers()
        .iter()
        .any(|r| r.reader_proxy.remote_reader_guid == guid)
}

/// Waits up to 20 s (bounded) for `ok`.
fn wait(what: &str, ok: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "waited 20 s for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_reader_that_comes_and_goes_leaves_no_topic_entry_behind() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // A domain of its own (the tests of other binaries run one at a time).
    let domain = 150 + (std::process::id() % 80) as u16;
    let qos: QosPolicies = QosPolicyBuilder::new().build();
    let (server, _writer) = server_with_writer(domain, &qos);
    let visitor = participant(domain);
    let vtopic = probe_topic(&visitor, &qos);
    let subscriber = visitor.create_subscriber(&qos).unwrap();
    let mut with_one = 0;
    for visit in 0..12 {
        let reader = subscriber
            .create_datareader_no_key_cdr::<u32>(&vtopic, None)
            .unwrap();
        wait("the server to see the reader", || {
            has_remote_reader(&server)
        });
        let n = sources(&server);
        if visit == 0 {
            with_one = n;
        }
        assert!(
            n <= with_one,
            "visit {visit}: the server knows the topic from {n} sources, {with_one} with the first reader"
        );
        drop(reader);
        wait("the server to forget the reader", || {
            !has_remote_reader(&server)
        });
    }
    assert!(
        with_one >= 2,
        "the server's own writer and the reader: {with_one}"
    );
    // The reader's entry goes with it: only the sources that stay are left.
    assert!(sources(&server) < with_one, "{} sources", sources(&server));
}

/// The least live heap over half a second (the DDS threads' buffers in flight come
/// and go; what stays is the floor).
fn heap_floor() -> isize {
    (0..25)
        .map(|_| {
            std::thread::sleep(Duration::from_millis(20));
            LIVE.load(Ordering::Relaxed)
        })
        .min()
        .unwrap()
}

#[test]
fn participants_that_come_and_go_leave_the_heap_flat() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let domain = 150 + ((std::process::id() + 40) % 80) as u16;
    let qos: QosPolicies = QosPolicyBuilder::new().build();
    let (server, _writer) = server_with_writer(domain, &qos);
    // The server's status events are taken as they come, as ros2-client's spinner
    // does (a channel nobody reads fills up to its bound and would count here as
    // growth); the readers reported lost are noted.
    let status = server.status_listener();
    // The test's own lists are made large enough up front, so that they allocate
    // nothing in the window below (a few visits a second, each reporting a few
    // readers lost).
    let mut lost: HashSet<GUID> = HashSet::with_capacity(1 << 15);
    let drain = |lost: &mut HashSet<GUID>| {
        while let Some(e) = status.try_recv_status() {
            if let DomainParticipantStatusEvent::ReaderLost { guid, .. } = e {
                lost.insert(guid);
            }
        }
    };
    let mut visitor_readers: Vec<GUID> = Vec::with_capacity(1 << 12);
    // Visitors for 14 s (longer than the discovery caches' 10 s) to warm up; then
    // for 20 s with the allocations made kept, and the heap's floor before and
    // after; then for 20 s more, so that what was in flight at the window's end
    // has gone, before the allocations of the window still live are counted.
    let t0 = Instant::now();
    let (mut visits, mut at_open, mut at_close) = (0usize, None, None);
    let (mut lingering, mut lingering_in_window) = (0usize, 0usize);
    while t0.elapsed() < Duration::from_secs(54) {
        drain(&mut lost);
        if at_open.is_none() && t0.elapsed() > Duration::from_secs(14) {
            at_open = Some((visits, heap_floor()));
            drain(&mut lost);
            counting::open_window();
        }
        if at_open.is_some() && at_close.is_none() && t0.elapsed() > Duration::from_secs(34) {
            counting::close_window();
            at_close = Some((visits, heap_floor()));
            drain(&mut lost);
        }
        let visitor = participant(domain);
        let vtopic = probe_topic(&visitor, &qos);
        let subscriber = visitor.create_subscriber(&qos).unwrap();
        let reader = subscriber
            .create_datareader_no_key_cdr::<u32>(&vtopic, None)
            .unwrap();
        // This visitor's reader (an earlier visitor's may linger, below).
        let guid = reader.guid();
        wait("the server to see the reader", || {
            knows_reader(&server, guid)
        });
        visitor_readers.push(guid);
        drop((reader, subscriber, vtopic, visitor));
        // A visitor's disposal can be lost on a loaded machine (it leaves at once);
        // the server then keeps it until its lease ends (and a minute in its
        // attic, fix 13). Such a visitor is counted, not waited for.
        let t = Instant::now();
        while knows_reader(&server, guid) && t.elapsed() < Duration::from_secs(3) {
            std::thread::sleep(Duration::from_millis(20));
        }
        if knows_reader(&server, guid) {
            lingering += 1;
            if at_open.is_some() && at_close.is_none() {
                lingering_in_window += 1;
            }
        }
        visits += 1;
    }
    drain(&mut lost);
    let (survived, blocks) = counting::survivors();
    let ((open_visits, open_floor), (close_visits, close_floor)) =
        (at_open.unwrap(), at_close.unwrap());
    // Every visitor's reader is reported lost to the status listeners (ros2-client
    // keeps its subscription counts by these), whether its own disposal was handled
    // or only its participant's (fix 13), once the lingering ones' leases end.
    let t = Instant::now();
    while visitor_readers.iter().any(|g| !lost.contains(g)) && t.elapsed() < Duration::from_secs(70)
    {
        std::thread::sleep(Duration::from_millis(100));
        drain(&mut lost);
    }
    let unreported = visitor_readers.iter().filter(|g| !lost.contains(g)).count();
    assert_eq!(
        unreported,
        0,
        "{unreported} of {} visitors' readers never reported lost",
        visitor_readers.len()
    );
    let n = close_visits - open_visits;
    assert!(n >= 10, "only {n} visits in 20 s");
    let per_visit = survived / n;
    eprintln!(
        "{n} visits in the window: {survived} bytes in {blocks} blocks allocated then and \
         live 20 s later, {per_visit} bytes a visit; live heap's floor {open_floor} -> \
         {close_floor} bytes over the window ({lingering_in_window} visitors in the \
         window and {lingering} of {visits} in all not yet forgotten 3 s after they left)"
    );
    // Without fixes 4 and 5, 14 to 16 KB a visit (the floors' difference); without
    // fix 14, 1.3 KB (the keys of every endpoint disposed of, kept by discovery's
    // readers); with it about 60 bytes. A visitor whose disposal was lost is kept
    // until its lease ends and a minute after: up to 16 KB each is allowed for.
    let bound = 400 * n + 16_384 * lingering_in_window;
    assert!(
        survived < bound,
        "{survived} bytes allocated while {n} visitors came and went are still live \
         ({per_visit} a visit; bound {bound})"
    );
}

/// A Volatile reader that matches a reliable writer late is told with one GAP that
/// the writer's earlier samples are not for it (vendor/README.md, fix 12). RustDDS
/// kept a set of every sequence number the writer had ever written for it, and
/// cloned the set for each repair round: a subscriber visiting a server that had
/// published for an hour (the soak's mesh states and coupling) raised its memory by
/// megabytes, more each visit (docs/bench/soak60_jemalloc_rss). The writer here has
/// written 300,000 samples; the peak heap while the reader matches and gets the
/// samples written after it must stay far under the set's 3 MB, and the reader must
/// get them (the GAP lets it deliver).
#[test]
fn a_reader_that_matches_late_costs_nothing_per_earlier_sample() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let domain = 150 + ((std::process::id() + 20) % 80) as u16;
    let qos: QosPolicies = QosPolicyBuilder::new()
        .reliability(policy::Reliability::Reliable {
            max_blocking_time: ros2_client::dds::rustdds::Duration::ZERO,
        })
        .durability(policy::Durability::Volatile)
        .history(policy::History::KeepLast { depth: 1 })
        .build();
    let (_server, writer) = server_with_writer(domain, &qos);
    const EARLIER: u32 = 300_000;
    // The writer's queue to its event loop is bounded: a write it refuses waits a
    // millisecond and goes again (20 s at most).
    let t0 = Instant::now();
    for i in 0..EARLIER {
        while writer.write(i, None).is_err() {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "sample {i} not taken in 20 s"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let visitor = participant(domain);
    let vtopic = probe_topic(&visitor, &qos);
    let subscriber = visitor.create_subscriber(&qos).unwrap();
    // The participants' discovery settles first; then only the match is counted.
    std::thread::sleep(Duration::from_secs(2));
    let base = heap_floor();
    PEAK.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
    let mut reader = subscriber
        .create_datareader_no_key_cdr::<u32>(&vtopic, None)
        .unwrap();
    let t0 = Instant::now();
    let mut got = None;
    let mut next = EARLIER;
    while got.is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the late reader got none of the samples written after it in 20 s"
        );
        writer.write(next, None).unwrap();
        next += 1;
        std::thread::sleep(Duration::from_millis(10));
        while let Ok(Some(s)) = reader.take_next_sample() {
            got = Some(*s.value());
        }
    }
    let peak = PEAK.load(Ordering::Relaxed) - base;
    eprintln!(
        "late reader: got sample {} after {:.2} s; the heap's peak {peak} bytes over its floor",
        got.unwrap(),
        t0.elapsed().as_secs_f64()
    );
    assert!(got.unwrap() >= EARLIER, "{got:?}: an earlier sample");
    assert!(
        peak < 1 << 20,
        "the match raised the heap by {peak} bytes at its peak"
    );
}
