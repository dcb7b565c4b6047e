//! RustDDS's discovery database forgets the topic data of a reader that has gone
//! (vendor/README.md, the vendored RustDDS's fix 4): a subscriber that comes and goes
//! on one of the server's topics, as RViz or Foxglove does all session long, used to
//! leave an entry behind per visit in the database's table of topics (the topic
//! stays, the server's writer keeps it), and the server's heap grew by it for as long
//! as it ran (docs/bench/soak*). Two RustDDS participants in one process on the
//! loopback interface: one keeps a writer on a topic, the other makes a reader on it
//! and drops it, twelve times; the first must then know the topic from no more
//! sources than it had with one reader.

use ros2_client::dds::rustdds::{
    DomainParticipant, DomainParticipantBuilder, QosPolicies, QosPolicyBuilder, Topic, TopicKind,
};
use std::time::{Duration, Instant};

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
    // A domain of its own (the tests of other binaries run one at a time).
    let domain = 150 + (std::process::id() % 80) as u16;
    let qos: QosPolicies = QosPolicyBuilder::new().build();
    let server = participant(domain);
    let topic = probe_topic(&server, &qos);
    let publisher = server.create_publisher(&qos).unwrap();
    let _writer = publisher
        .create_datawriter_no_key_cdr::<u32>(&topic, None)
        .unwrap();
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
