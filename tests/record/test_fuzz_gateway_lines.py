"""Fuzzing the gateway path end to end: whatever a gateway sends, the listener, raw/, the decoder,
the stream writer and 'h4lo check' never raise, every line is accounted, and nothing is written
outside the session."""

import json

from hypothesis import HealthCheck, given, settings, strategies as st

from h4lo.check import check_session
from h4lo.record import gateway
from h4lo.record.listener import GatewayListener
from h4lo.record.replay import rebuild_streams
from h4lo.record.writer import EventLog, RawLog
from h4lo.session import Session
from h4lo.testing import tree_digest

ANY_CHAR = st.characters(min_codepoint=0, max_codepoint=0x10FFFF, blacklist_categories=())
NAMES = st.one_of(st.text(ANY_CHAR, max_size=12), st.integers(-5, 5), st.floats(), st.booleans(), st.none(),
                  st.lists(st.integers(), max_size=2))
VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-1000, 1000), st.text(ANY_CHAR, max_size=5),
                   st.booleans(), st.none())


@st.composite
def gateway_line(draw) -> bytes:
    """A line as a careless or hostile gateway might send it."""
    kind = draw(st.sampled_from(["object", "object", "object", "bytes", "json"]))
    if kind == "bytes":
        return draw(st.binary(min_size=1, max_size=80)).replace(b"\n", b" ")
    if kind == "json":
        return json.dumps(draw(st.recursive(VALUES, lambda v: st.lists(v, max_size=3), max_leaves=5))).encode()
    obj = {"t": draw(VALUES), "ap": draw(NAMES), "tag": draw(NAMES), "rssi": draw(VALUES)}
    if draw(st.booleans()):
        obj["token"] = draw(st.sampled_from(["s3cret", "wrong", 7]))
    text = json.dumps(obj, ensure_ascii=draw(st.booleans()), allow_nan=True)
    return text.encode("utf-8", "surrogatepass").replace(b"\n", b" ")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(gateway_line(), min_size=1, max_size=25), st.sampled_from([None, "s3cret"]))
def test_fuzz_gateway_lines_to_streams(tmp_path_factory, lines, token):
    root = tmp_path_factory.mktemp("fuzz")
    (root / "mine").mkdir()
    (root / "mine" / "victim.txt").write_text("the user's")
    before = tree_digest(root / "mine")
    session = Session.create(root / "s", "s")
    log = RawLog(session.path / "raw", "rss")
    EventLog(session.path / "raw" / "events.csv").close()
    problems = []
    listener = GatewayListener("127.0.0.1", 0, lambda data, tag: log.append(data, 1.0, tag),
                               lambda kind, count, detail: problems.append(count), token=token)
    try:
        for data in lines:
            listener.offer(data, gateway.TAG_UDP, "127.0.0.1")
    finally:
        listener.close()
        log.close()
    session.update_manifest(streams={
        "rss": {"kind": "table", "file": "streams/rss.csv", "clock": "session", "raw": log.files, "decoder": "gateway-jsonl"},
        "drops": {"kind": "table", "file": "streams/drops.csv", "clock": "session", "raw": ["raw/events.csv"],
                  "decoder": "recorder-drops"}})
    rebuild_streams(Session.open(session.path))
    assert check_session(session.path) == []
    accepted = listener.counts["accepted"]
    assert accepted + sum(problems) == sum(1 for data in lines if data.strip())
    opened = Session.open(session.path)
    bad = list(opened.read_table("drops")["kind"]).count("bad_line")
    assert len(opened.read_table("rss")["t"]) + bad == accepted
    if token is not None:
        assert b"s3cret" not in (session.path / "raw" / "rss.bin").read_bytes()
    assert tree_digest(root / "mine") == before and sorted(p.name for p in root.iterdir()) == ["mine", "s"]
