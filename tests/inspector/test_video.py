"""Camera video: LeRobot video metadata, Rerun video assets and frame references (RrdReader)."""

from __future__ import annotations

import itertools
import uuid
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from calibra_engine.formats import load_dataset
from calibra_engine.formats.lerobot.video import VideoIndex, read_video_index
from inspector.video import EpisodeVideos, frame_times_ns, video_index_for
from layouts.inspector import inspector_blueprint, video_note_key
from tests.conftest import shared_dataset
from tests.inspector import blueprint_views, chunks_of, drain

DEMO = Path(__file__).resolve().parents[2] / "assets" / "demo"
CAMERA = "observation.images.front"
G1_CAMERA = "observation.images.cam_high"


@pytest.fixture
def recording():
    rec = rr.RecordingStream("calibra_test", recording_id=str(uuid.uuid4()))
    memory = rec.memory_recording()
    yield rec, memory
    rec.disconnect()


@pytest.fixture(scope="module")
def demo_batch():
    return load_dataset(DEMO)


def test_frame_times_follow_lerobots_rule_and_snap_to_real_frames():
    file_ns = np.arange(0, 10_000_000_000, 66_666_667)  # a 15 fps file, 10 s
    rows_s = np.arange(30) / 30.0 + 5.0  # 30 Hz rows whose clock starts at 5 s
    times, n_past = frame_times_ns(file_ns, rows_s, from_s=2.0, fps_hz=30.0)
    assert n_past == 0
    assert set(times) <= set(file_ns)  # every reference is a frame the file has
    # row k wants from_s + (t_k - t_0) = 2 s + k/30 s: the nearest frame (earlier on a tie)
    wanted = np.round((2.0 + np.arange(30) / 30.0) * 1e9)
    nearest = np.abs(file_ns[None, :] - wanted[:, None]).argmin(axis=1)  # brute force
    np.testing.assert_array_equal(times, file_ns[nearest])
    short = frame_times_ns(file_ns[:5], rows_s, from_s=0.0, fps_hz=30.0)
    # 5 frames end at 0.267 s; rows wanting more than one period past it (k/30 s > 0.333 s,
    # k = 11 … 29) are counted as past the end and hold the last frame
    assert short[1] == 19 and set(short[0][11:]) == {file_ns[4]}


def test_demo_declares_one_camera_with_contiguous_windows():
    index = read_video_index(DEMO)
    assert index.layout == "v3.0" and index.cameras == (CAMERA,)
    clips = [index.clips(e)[0] for e in range(60)]
    assert all(c.problem == "" and c.shared for c in clips)
    assert clips[0].from_s == 0.0
    for a, b in itertools.pairwise(clips):
        assert b.from_s == pytest.approx(a.to_s)  # one concatenated file, back to back


def test_video_asset_once_and_one_frame_reference_per_row(demo_batch, recording, tmp_path):
    rec, memory = recording
    videos = EpisodeVideos(video_index_for(demo_batch))
    positions = [demo_batch.position_of(7), demo_batch.position_of(25)]
    notes = [videos.log_episode(rec, demo_batch, p) for p in positions]
    assert notes == [{}, {}]
    chunks = drain(memory, tmp_path / "v.rrd")
    assets = [(p, b) for p, b in chunks if "AssetVideo:blob" in b.schema.names]
    assert len(assets) == 1  # the shared file is sent once for both episodes
    asset_path = assets[0][0]
    assert asset_path.startswith("/videos/observation_images_front/")
    video_file = read_video_index(DEMO).clips(7)[0].path
    frames_ns = np.asarray(rr.AssetVideo(path=video_file).read_frame_timestamps_nanos())
    for position, episode in zip(positions, (7, 25), strict=True):
        entity = f"/episodes/{episode}/video/observation_images_front"
        times = chunks_of(chunks, entity, "VideoFrameReference:timestamp")[0]
        steps = chunks_of(chunks, entity, "step")[0]
        n_rows = int(demo_batch.lengths[position])
        assert times.size == n_rows  # count = rows
        np.testing.assert_array_equal(steps, np.arange(n_rows))
        clip = read_video_index(DEMO).clips(episode)[0]
        assert np.isin(times, frames_ns).all()
        assert clip.from_s * 1e9 - 1 <= times.min() and times.max() <= clip.to_s * 1e9
        assert np.all(np.diff(times) >= 0)  # the video moves forward with the traces
        reference = chunks_of(chunks, entity, "VideoFrameReference:video_reference")[0]
        assert str(reference[0]) == asset_path.lstrip("/")


def test_missing_and_unreadable_files_are_notes_not_failures(demo_batch, recording, tmp_path):
    rec, memory = recording
    root = tmp_path / "ds"
    broken = root / "videos" / "chunk-000" / "cam" / "episode_000000.mp4"
    broken.parent.mkdir(parents=True)
    broken.write_bytes(b"not an mp4 at all")
    template = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
    index = VideoIndex(root, "v2.1", ("cam",), template)
    batch = demo_batch.select([0, 1])  # episode indexes 0 and 1
    videos = EpisodeVideos(index)
    unreadable = videos.log_episode(rec, batch, 0)
    missing = videos.log_episode(rec, batch, 1)
    key = video_note_key("cam")
    assert "cannot read video file videos/chunk-000/cam/episode_000000.mp4" in unreadable[key]
    assert "video file videos/chunk-000/cam/episode_000001.mp4 is missing" in missing[key]
    chunks = drain(memory, tmp_path / "n.rrd")
    assert not any("AssetVideo:blob" in b.schema.names for _, b in chunks)
    # the layout shows the note where the camera would be
    views = blueprint_views(
        inspector_blueprint(episode_index=1, cameras=["cam"], notes=missing), tmp_path / "b.rbl"
    )
    assert views["camera cam"]["origin"] == "notes/video/cam"
    assert views["camera cam"]["kind"] == "TextDocument"


def test_g1_episodes_with_and_without_their_video_file(recording, tmp_path):
    root = shared_dataset("g1_inspire_lerobot")
    rec, memory = recording
    batch = load_dataset(root)
    videos = EpisodeVideos(video_index_for(batch))
    assert videos.cameras == (G1_CAMERA,)
    with_video = videos.log_episode(rec, batch, batch.position_of(28))
    without = videos.log_episode(rec, batch, batch.position_of(0))
    assert with_video == {}
    assert "episode_000000.mp4 is missing" in without[video_note_key(G1_CAMERA)]
    chunks = drain(memory, tmp_path / "g1.rrd")
    entity = "/episodes/28/video/observation_images_cam_high"
    times = chunks_of(chunks, entity, "VideoFrameReference:timestamp")[0]
    n_rows = int(batch.lengths[batch.position_of(28)])
    assert times.size == n_rows == 278
    file_ns = rr.AssetVideo(
        path=root / "videos/chunk-000/observation.images.cam_high/episode_000028.mp4"
    ).read_frame_timestamps_nanos()
    np.testing.assert_array_equal(times, file_ns)  # the files' frames match the rows 1:1
    assert not any(p.startswith("/episodes/0/video") for p, _ in chunks)
