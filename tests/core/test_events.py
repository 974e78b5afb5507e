from splam_filter.core.events import EventHub, emit


def test_hub_prefix_and_unsubscribe():
    hub = EventHub()
    seen, slam = [], []
    unsub = hub.subscribe(seen.append)
    hub.subscribe(slam.append, prefix="slam.")
    hub.emit("slam.frame", 1.0, x=1)
    hub.emit("filter.decision", 2.0)
    assert [e.kind for e in seen] == ["slam.frame", "filter.decision"]
    assert [e.payload for e in slam] == [{"x": 1}]
    unsub()
    hub.emit("slam.frame")
    assert len(seen) == 2 and len(slam) == 2
    emit(None, "anything")  # no hub: nothing happens, no error
