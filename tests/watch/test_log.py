import json

from calibra_engine.watch.log import EpisodeLog


def _record(index, content="00ff"):
    return {
        "source": f"data/episode_{index:06d}.parquet",
        "episode_index": index,
        "content_hash": content,
        "verdict": "PASS",
    }


def test_append_is_one_flushed_line_per_episode(tmp_path):
    path = tmp_path / "log" / "watch.jsonl"
    log = EpisodeLog(path)
    log.append(_record(0))
    # flushed at once: a reader sees the whole record before close
    lines = path.read_text().splitlines()
    assert [json.loads(line)["episode_index"] for line in lines] == [0]
    assert json.loads(lines[0])["schema_version"] == "1.0"
    log.append(_record(0))  # same key: not written twice
    log.close()
    assert len(path.read_text().splitlines()) == 1


def test_restart_dedupes_and_repairs_a_partial_last_line(tmp_path):
    path = tmp_path / "watch.jsonl"
    with EpisodeLog(path) as log:
        log.append(_record(0))
        log.append(_record(1))
    with open(path, "a") as handle:
        handle.write('{"source": "data/episode_000002.parquet", "episo')  # killed mid-write
    log = EpisodeLog(path)
    assert ("data/episode_000001.parquet", 1, "00ff") in log
    assert ("data/episode_000002.parquet", 2, "00ff") not in log
    log.append(_record(1))  # already logged before the restart
    log.append(_record(2))  # the partial record is written again, whole
    log.append(_record(2, content="beef"))  # re-recorded under the same name: new content
    log.close()
    records = [json.loads(line) for line in path.read_text().splitlines()]
    assert [(r["episode_index"], r["content_hash"]) for r in records] == [
        (0, "00ff"),
        (1, "00ff"),
        (2, "00ff"),
        (2, "beef"),
    ]
