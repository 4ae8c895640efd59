"""Mutated bags: the reader, the player's loading path and recover end every one as ok,
partial (readable part + a warning) or one clear BagError line; none crashes, hangs or
blows its memory, and nothing that lies before the damage is lost. Plus the reader
fixes the campaign led to, one by one, and a real bag_player process on a cut bag.
"""
from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lapcam_nodes.bag import BagCorruptError, BagError, BagReader, BagWriter, recover
from offline.bag_fuzz import FAILURES, KINDS, make_seeds, run_player_process

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_712_345_678_000_000_000


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    return {s.name: s for s in make_seeds(tmp_path_factory.mktemp("fuzzseeds"))}


def _bag(tmp_path: Path, seed, data: bytes, name: str = "b", metadata: str | None = None) -> Path:
    d = tmp_path / name
    d.mkdir()
    (d / seed.mcap_name).write_bytes(data)
    (d / "metadata.yaml").write_text(seed.metadata if metadata is None else metadata)
    return d


def _chunks(seed):
    return [(off, ln) for off, op, ln in seed.records if op == 6]


# ----------------------------------------------------------------------------- the campaign
@pytest.mark.timeout(90)
def test_seeded_sample_has_no_crash_hang_or_memory_outcome(tmp_path):
    """3 bags of every mutation kind through reader, player-load path and recover, each in a
    forked child (10 s, 2 GiB). Run as its own process: the campaign forks, and a test
    process that ran DDS has threads."""
    n = 3 * len(KINDS)
    out = tmp_path / "fuzz.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OPENBLAS_NUM_THREADS="1")
    res = subprocess.run([sys.executable, "-m", "offline.bag_fuzz", "--n", str(n), "--seed", "7",
                          "--workers", "2", "--json", str(out), "--workdir", str(tmp_path / "w")],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=80)
    assert out.exists(), res.stderr[-2000:]
    doc = json.loads(out.read_text())
    cases = {c["index"]: c for c in doc["cases"]}
    assert {c["kind"] for c in cases.values()} == set(KINDS)
    results = doc["results"]
    assert len(results) == 3 * n
    bad = [r for r in results if r["outcome"] in FAILURES]
    assert not bad, "\n".join(f"{r['kind']} {r['target']} {r['outcome']}: {r['detail']} :: "
                              f"{r['message'][:300]}" for r in bad)
    assert res.returncode == 0, res.stdout[-2000:]
    for r in results:
        assert r["wall_s"] < 10.0
        if r["outcome"] == "rejected":  # checked here again, not only by the fuzzer
            msg, path = r["message"], Path(cases[r["index"]]["path"])
            assert msg and "\n" not in msg and "Traceback" not in msg, msg
            assert str(path) in msg or path.name in msg, msg
        intact = cases[r["index"]]["intact_min"]
        if r["target"] in ("reader", "recover") and intact and r["outcome"] != "rejected":
            assert r["messages"] >= intact, r
    outcomes = {r["outcome"] for r in results}
    assert {"ok", "partial", "rejected"} <= outcomes  # all three verdicts were exercised
    assert doc["summary"]["peak_rss_kb"] < 2 * 1024 * 1024


# ----------------------------------------------------------------------------- the fixes
@pytest.mark.timeout(60)
def test_damaged_summary_falls_back_to_a_scan(seeds, tmp_path):
    """A flipped bit in the summary used to reject the whole bag ('damaged summary') or,
    worse, pass unnoticed (statistics, chunk index); its CRC now decides and every message
    is read by a linear scan."""
    s = seeds["zstd"]
    total = len(s.messages)
    for k, off in enumerate((s.summary_start + 3, s.summary_start + 40, len(s.data) - 37 + 12)):
        data = bytearray(s.data)
        data[off] ^= 0x10
        r = BagReader(_bag(tmp_path, s, bytes(data), f"s{k}"))
        got = list(r.decoded())
        assert len(got) == total
        assert r.last_report.summary_damaged and not r.last_report.ok
        assert r.message_count == total and r.time_range() == (s.messages[0][2], s.messages[-1][2])


@pytest.mark.timeout(60)
def test_broken_framing_resumes_at_next_chunk(seeds, tmp_path):
    """A chunk whose length field is destroyed costs that chunk only (closed or unclosed
    file); before, the reader raised or stopped there."""
    for name in ("zstd", "unclosed", "none"):
        s = seeds[name]
        chunks = _chunks(s)
        off, ln = chunks[2]
        data = bytearray(s.data)
        struct.pack_into("<Q", data, off + 1, 2**63)
        r = BagReader(_bag(tmp_path, s, bytes(data), f"f_{name}"))
        got = [t for _, _, t, _ in r.messages()]
        assert len(got) == len(s.messages) - s.chunk_msgs[off], name
        assert r.last_report.corrupt_chunks == 1
        assert any("resumed at the next chunk" in p for p in r.last_report.problems)
        with pytest.raises(BagCorruptError):
            list(r.messages(tolerate_truncation=False))
        rep = recover(r.path, tmp_path / f"fixed_{name}")
        assert rep.messages == len(got) and BagReader(tmp_path / f"fixed_{name}").complete


@pytest.mark.timeout(60)
def test_huge_claimed_sizes_stay_small_in_memory(seeds, tmp_path):
    """A chunk claiming 2**63 uncompressed bytes was handed to zstd as its output limit;
    decompression is now streamed and capped by the chunk's own bytes."""
    import resource

    s = seeds["zstd"]
    off, _ = _chunks(s)[1]
    data = bytearray(s.data)
    struct.pack_into("<Q", data, off + 9 + 16, 2**63)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    r = BagReader(_bag(tmp_path, s, bytes(data)))
    n = sum(1 for _ in r.messages())
    assert n == len(s.messages) - s.chunk_msgs[off]
    assert any("CRC" in p or "size" in p or "claims" in p for p in r.last_report.problems)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200 * 1024


@pytest.mark.timeout(60)
def test_undecodable_payload_is_one_bag_error_line(seeds, tmp_path):
    """rclpy's RMWError and the dynamic decoder's UnicodeDecodeError used to escape
    decoded() as tracebacks; now a BagCorruptError names the bag, topic and type, after
    the messages before it were yielded."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    bag = tmp_path / "garbage"
    with BagWriter(bag, trim_cdr=False) as w:
        w.add_topic("/s", "std_msgs/msg/String")
        w.write("/s", serialize_message(String(data="fine")), T0)
        w.write("/s", b"\x00\x01\x00\x00\xff\xff\xff\x7f" + b"x" * 8, T0 + 1)
    r = BagReader(bag)
    seen = []
    with pytest.raises(BagCorruptError) as ei:
        for m in r.decoded():
            seen.append(m[3].data)
    msg = str(ei.value)
    assert seen == ["fine"] and "\n" not in msg
    assert str(bag) in msg and "/s" in msg and "std_msgs/msg/String" in msg


@pytest.mark.timeout(60)
def test_damaged_metadata_and_odd_folders(seeds, tmp_path):
    """metadata.yaml is a hint, not the data: whatever is wrong with it (wrong types, deep
    nesting that took PyYAML >10 s, paths out of the folder, a false compression mode),
    every message of the intact .mcap is read and recovered."""
    import zstandard

    s = seeds["zstd"]
    false_mode = s.metadata.replace("compression_mode: ''", "compression_mode: file")
    assert false_mode != s.metadata
    for k, text in enumerate(["rosbag2_bagfile_information:\n  relative_file_paths: 5\n",
                              "x: " + "[" * 5000 + "]" * 5000 + "\n",
                              "rosbag2_bagfile_information:\n  relative_file_paths: ['../../etc/hostname']\n",
                              "rosbag2_bagfile_information:\n  custom_data: 'not a map'\n",
                              false_mode]):
        d = _bag(tmp_path, s, s.data, f"m{k}", metadata=text)
        t0 = time.monotonic()
        assert len(list(BagReader(d).decoded())) == len(s.messages), text[:40]
        assert time.monotonic() - t0 < 5.0
        assert recover(d, tmp_path / f"m{k}_fixed").messages == len(s.messages)
    # a bag that really is rosbag2 file-compressed is still refused, in one line
    d = tmp_path / "fc"
    d.mkdir()
    (d / "fc_0.mcap.zstd").write_bytes(zstandard.ZstdCompressor().compress(s.data))
    (d / "metadata.yaml").write_text(false_mode.replace(s.mcap_name, "fc_0.mcap.zstd"))
    with pytest.raises(BagError, match="'file' compression is not supported"):
        BagReader(d)
    d = tmp_path / "dir_mcap"
    (d / "x.mcap").mkdir(parents=True)
    with pytest.raises(BagError, match="no .mcap file"):
        BagReader(d)


# ----------------------------------------------------------------------------- real player
@pytest.mark.timeout(60)
def test_player_process_plays_a_cut_bag_and_rejects_a_headless_one(seeds, tmp_path):
    """The real node, on this session's private domain (conftest), stopped by its id at 10 s."""
    s = seeds["zstd"]
    chunks = _chunks(s)
    cut = chunks[3][0] + chunks[3][1] // 2  # inside the 4th chunk
    prov = s.metadata.replace("custom_data: null", "custom_data:\n    lapcam.provisional: 'true'")
    bag = _bag(tmp_path, s, s.data[:cut], "cut", prov)
    want = s.intact_before(cut)
    assert 0 < want < len(s.messages)
    res = run_player_process(str(bag), dict(os.environ), timeout_s=10.0, log_dir=tmp_path)
    log = (tmp_path / "player_cut.log").read_text()
    assert res.outcome == "ok", log[-2000:]
    counts = res.message.split("published ", 1)[1]
    assert sum(int(x.split("=")[1]) for x in counts.split(", ")) == want, log[-1500:]
    assert "file cut inside a chunk" in log and "Traceback" not in log
    headless = _bag(tmp_path, s, s.data[:12], "headless")
    res = run_player_process(str(headless), dict(os.environ), timeout_s=10.0, log_dir=tmp_path)
    log = (tmp_path / "player_headless.log").read_text()
    assert res.outcome == "rejected", log[-2000:]
    assert res.message.startswith("error: ") and "headless" in res.message and res.wall_s < 10
