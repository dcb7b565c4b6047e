//! The live view's server as the node starts it (`serve --foxglove`); what a Foxglove
//! client receives is tested by `tests/interop/foxglove.py`.

use palpate::live::{parse_addr, Channel, LiveError, LiveMsg, LiveView, DEFAULT_ADDR};
use palpate::msgs::{MeshTopology, WrenchStamped};
use std::net::SocketAddr;

/// A live view on a free loopback port with one tool, `probe`.
fn loopback_view() -> LiveView {
    let names = vec!["probe".to_string()];
    LiveView::start(
        "127.0.0.1:0".parse().unwrap(),
        "/palpate",
        &names,
        MeshTopology::default(),
    )
    .unwrap()
}

#[test]
fn addresses_of_foxglove_flag() {
    assert_eq!(
        parse_addr(DEFAULT_ADDR).unwrap(),
        "127.0.0.1:8765".parse::<SocketAddr>().unwrap()
    );
    // A bare port is on loopback.
    assert_eq!(
        parse_addr("9000").unwrap(),
        "127.0.0.1:9000".parse::<SocketAddr>().unwrap()
    );
    assert_eq!(
        parse_addr("0.0.0.0:8765").unwrap(),
        "0.0.0.0:8765".parse::<SocketAddr>().unwrap()
    );
    let e = parse_addr("localhost:8765").unwrap_err();
    assert!(matches!(e, LiveError::Addr(_)));
    assert!(e.to_string().contains("localhost:8765"), "{e}");
}

#[test]
fn starts_on_loopback_wants_nothing_unsubscribed_and_names_a_taken_port() {
    let lv = loopback_view();
    let addr = lv.addr();
    assert!(addr.ip().is_loopback() && addr.port() != 0, "{addr}");
    // No client: the loop builds nothing for it.
    assert!(!lv.wants_frame());
    assert!(!lv.wants(Channel::Wrench(0)));
    assert!(!lv.wants(Channel::Diagnostics));
    assert!(!lv.wants(Channel::Wrench(1)), "no such tool");
    // Offering never waits, and is taken while the queue has room.
    assert!(lv.offer(0, LiveMsg::Wrench(0, WrenchStamped::default())));
    assert_eq!(lv.dropped(), 0);
    // A second server on the same port: refused, naming the address.
    let e = LiveView::start(
        addr,
        "/palpate",
        &["probe".to_string()],
        MeshTopology::default(),
    )
    .err()
    .expect("the port is taken");
    assert!(matches!(e, LiveError::Server { .. }), "{e}");
    assert!(e.to_string().contains(&addr.to_string()), "{e}");
    lv.finish();
}

/// The SDK's report of a client's full queue (foxglove 0.30's words, its target)
/// is counted by the layer `palpate` installs, and nothing else is; a live view
/// counts from its start.
#[test]
fn the_sdks_full_queue_reports_are_counted() {
    use palpate::live::SdkDropReports;
    use tracing_subscriber::layer::SubscriberExt;
    let subscriber = tracing_subscriber::registry().with(SdkDropReports::layer());
    tracing::subscriber::with_default(subscriber, || {
        let lv = loopback_view();
        assert_eq!(lv.outbox_full(), Some(0));
        let before = SdkDropReports::count().unwrap();
        tracing::info!(
            target: "foxglove::websocket::connected_client::send_lossy",
            "outbox for client {} full",
            "127.0.0.1:40000"
        );
        // Other events of the SDK, and the same words from elsewhere, are not.
        tracing::info!(target: "foxglove::websocket::server", "client 127.0.0.1:40000 connected");
        tracing::warn!(target: "palpate", "outbox for client 127.0.0.1:40000 full");
        tracing::debug!(
            target: "foxglove::websocket::connected_client::send_lossy",
            "outbox for client 127.0.0.1:40000 full"
        );
        assert_eq!(SdkDropReports::count(), Some(before + 1));
        assert_eq!(lv.outbox_full(), Some(1));
        assert_eq!(lv.logged(), 0, "no client, nothing handed to the SDK");
        assert_eq!(lv.finish(), Some(1));
    });
}
