"""The mission log: append-only JSON Lines flushed per record; the reader tolerates a torn last line."""

from __future__ import annotations

import json
import math

import pytest

from mission.log import LOG_FORMAT, LogError, MissionLog, read_log


def _header(log: MissionLog) -> None:
    log.write("header", 0.0, format=LOG_FORMAT)


def test_every_record_is_on_disk_as_soon_as_it_is_written(tmp_path):
    p = tmp_path / "m.jsonl"
    with MissionLog(p) as log:
        _header(log)
        log.write("sample", 1.0, co2_ppm=421.5)
        lines = p.read_text().splitlines()          # read while the writer is still open
        assert [json.loads(x)["type"] for x in lines] == ["header", "sample"]
        assert json.loads(lines[1])["co2_ppm"] == 421.5 and json.loads(lines[1])["t_s"] == 1.0


def test_fsync_option_writes_the_same_records(tmp_path):
    p = tmp_path / "m.jsonl"
    with MissionLog(p, fsync=True) as log:
        _header(log)
        log.write("note", 0.5, x=1)
    assert [r["type"] for r in read_log(p).records] == ["header", "note"]


def test_non_finite_numbers_are_written_as_text_so_the_line_stays_json(tmp_path):
    p = tmp_path / "m.jsonl"
    with MissionLog(p) as log:
        _header(log)
        log.write("pose", 1.0, age_s=math.inf, v=float("nan"))
    rec = read_log(p).records[1]
    assert (rec["age_s"], rec["v"]) == ("inf", "nan")


def test_reader_drops_a_truncated_last_line_and_says_so(tmp_path):
    p = tmp_path / "m.jsonl"
    with MissionLog(p) as log:
        _header(log)
        log.write("sample", 1.0, co2_ppm=430.0)
    with open(p, "a") as f:
        f.write('{"type":"sample","t_s":2.0,"co2_p')          # the crash came mid-write
    c = read_log(p)
    assert c.truncated and [r["type"] for r in c.records] == ["header", "sample"]


def test_a_malformed_line_before_the_end_is_an_error_naming_the_line(tmp_path):
    p = tmp_path / "m.jsonl"
    p.write_text(json.dumps({"type": "header", "format": LOG_FORMAT}) + "\n{oops\n" + '{"type":"x"}\n')
    with pytest.raises(LogError, match=r"m.jsonl:2: malformed"):
        read_log(p)


def test_a_log_without_header_or_of_another_format_is_refused(tmp_path):
    p = tmp_path / "m.jsonl"
    p.write_text('{"type":"sample"}\n')
    with pytest.raises(LogError, match="not a header"):
        read_log(p)
    p.write_text('{"type":"header","format":"other/9"}\n')
    with pytest.raises(LogError, match="format"):
        read_log(p)


def test_a_new_mission_never_overwrites_an_existing_log(tmp_path):
    p = tmp_path / "m.jsonl"
    with MissionLog(p) as log:
        _header(log)
    with pytest.raises(LogError, match="already exists"):
        MissionLog(p).open()


def test_appending_cuts_a_torn_record_and_continues(tmp_path):
    p = tmp_path / "m.jsonl"
    with MissionLog(p) as log:
        _header(log)
    with open(p, "a") as f:
        f.write('{"type":"sam')
    with MissionLog(p, append=True) as log:
        assert log.torn_bytes_dropped == len('{"type":"sam')
        log.write("resume", 5.0)
    c = read_log(p)
    assert not c.truncated and [r["type"] for r in c.records] == ["header", "resume"]


def test_appending_keeps_a_complete_record_that_lost_only_its_newline(tmp_path):
    p = tmp_path / "m.jsonl"
    p.write_text(json.dumps({"type": "header", "format": LOG_FORMAT}) + "\n" + '{"type":"sample","t_s":1}')
    assert [r["type"] for r in read_log(p).records] == ["header", "sample"]
    with MissionLog(p, append=True) as log:
        log.write("resume", 2.0)
    assert [r["type"] for r in read_log(p).records] == ["header", "sample", "resume"]


def test_close_closes_the_file_and_fsyncs_only_when_configured(tmp_path, monkeypatch):
    import os

    import mission.log as mlog
    synced = []
    real_fsync = os.fsync

    def spy(fd):
        synced.append(fd)
        real_fsync(fd)
    monkeypatch.setattr(mlog.os, "fsync", spy)
    for fsync, expected in ((False, 0), (True, 2)):       # with fsync: one for the record, one at close
        synced.clear()
        log = MissionLog(tmp_path / f"{fsync}.jsonl", fsync=fsync).open()
        f = log._f
        log.write("header", 0.0, format=LOG_FORMAT)
        log.close()
        assert f.closed and not log.is_open and len(synced) == expected
        log.close()                                           # idempotent
        with pytest.raises(LogError, match="after close"):
            log.write("x", 1.0)


def test_a_log_path_that_is_a_folder_is_refused_clearly(tmp_path):
    (tmp_path / "mission.jsonl").mkdir()
    with pytest.raises(LogError, match="is not a regular file"):
        MissionLog(tmp_path / "mission.jsonl").open()
