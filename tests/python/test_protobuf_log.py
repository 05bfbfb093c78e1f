"""`primas record --log-format protobuf` read by the MCAP project's own protobuf decoder
(`mcap-protobuf-support`, from the schema stored in the file, as Foxglove reads it), and
equal to the JSON recording of the same stream."""

import json

import pytest

from primas_cli import run_primas as run


def test_protobuf_centres_decode_with_the_schema_in_the_file(tmp_path):
    reader_mod = pytest.importorskip("mcap.reader")
    decoder = pytest.importorskip("mcap_protobuf.decoder")
    run("simulate", "--scene", "walk", "--frames", "60", "--out", tmp_path / "walk.bin")
    run("record", "--input", tmp_path / "walk.bin", "--out", tmp_path / "json.mcap")
    run("record", "--input", tmp_path / "walk.bin", "--out", tmp_path / "pb.mcap", "--log-format", "protobuf")

    with open(tmp_path / "json.mcap", "rb") as f:
        as_json = [json.loads(m.data) for _, _, m in reader_mod.make_reader(f).iter_messages(topics=["/primas/centres"])]
    with open(tmp_path / "pb.mcap", "rb") as f:
        reader = reader_mod.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        as_pb = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/primas/centres"])]
    assert len(as_pb) == len(as_json) == 60
    for j, p in zip(as_json, as_pb):
        assert type(p).DESCRIPTOR.full_name == "primas.CentresFrame"
        assert p.frame == j["frame"] and p.timestamp_us == j["timestamp_us"]
        assert p.camera_count == len(j["cameras"])
        by_camera = {c.camera: c for c in p.cameras}
        for k, cam in enumerate(j["cameras"]):
            if cam is None:
                assert k not in by_camera
                continue
            c = by_camera[k]
            assert c.status == cam["status"]
            assert list(zip(c.x, c.y, c.area, c.flags)) == [tuple(m) for m in cam["markers"]]
    # primas reads both the same.
    assert json.loads(run("info", "--json", tmp_path / "pb.mcap"))["frames"] == 60


def test_protobuf_points_decode_with_the_schema_in_the_file(tmp_path):
    """A track file as protobuf (`reconstruct --log-format protobuf`), decoded from the
    schemas in the file: the JSON track file's points bit for bit, and its spheres as
    Foxglove's own SceneUpdate."""
    reader_mod = pytest.importorskip("mcap.reader")
    decoder = pytest.importorskip("mcap_protobuf.decoder")
    run("simulate", "--scene", "walk", "--frames", "40", "--out", tmp_path / "walk.bin", "--truth", tmp_path / "truth")
    cameras = tmp_path / "truth" / "true-cameras.json"
    run("record", "--input", tmp_path / "walk.bin", "--cameras", cameras, "--out", tmp_path / "walk.mcap")
    run("reconstruct", tmp_path / "walk.mcap", "--out", tmp_path / "json.mcap")
    run("reconstruct", tmp_path / "walk.mcap", "--log-format", "protobuf", "--out", tmp_path / "pb.mcap")
    with open(tmp_path / "json.mcap", "rb") as f:
        as_json = [json.loads(m.data) for _, _, m in reader_mod.make_reader(f).iter_messages(topics=["/primas/points"])]
    with open(tmp_path / "pb.mcap", "rb") as f:
        reader = reader_mod.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        as_pb = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/primas/points"])]
    assert len(as_pb) == len(as_json) == 40
    for j, p in zip(as_json, as_pb):
        assert type(p).DESCRIPTOR.full_name == "primas.PointsFrame"
        assert p.frame == j["frame"] and p.timestamp_us == j["timestamp_us"]
        assert list(p.track) == [q["track"] for q in j["points"]]
        assert list(zip(p.x, p.y, p.z)) == [tuple(q["position"]) for q in j["points"]]
        assert list(p.rms_px) == [q["rms_px"] for q in j["points"]]
        assert list(p.cameras) == [q["cameras"] for q in j["points"]]
        assert not p.label and not p.views
    assert json.loads(run("info", "--json", tmp_path / "pb.mcap"))["points"] == sum(len(j["points"]) for j in as_json)
    # The spheres are Foxglove's own SceneUpdate: its generated class reads them, and they
    # draw what the JSON track file's draw.
    foxglove = pytest.importorskip("foxglove_schemas_protobuf.SceneUpdate_pb2")
    with open(tmp_path / "json.mcap", "rb") as f:
        json_scenes = [json.loads(m.data) for _, _, m in reader_mod.make_reader(f).iter_messages(topics=["/markers"])]
    with open(tmp_path / "pb.mcap", "rb") as f:
        reader = reader_mod.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        scenes = list(reader.iter_decoded_messages(topics=["/markers"]))
    assert len(scenes) == len(json_scenes) == 40
    for (schema, _, message, decoded), j in zip(scenes, json_scenes):
        assert schema.name == "foxglove.SceneUpdate" and schema.encoding == "protobuf"
        theirs = foxglove.SceneUpdate.FromString(message.data)
        want = j["entities"][0]
        for scene in (decoded, theirs):
            e = scene.entities[0]
            assert (e.frame_id, e.id) == (want["frame_id"], want["id"])
            assert (e.timestamp.seconds, e.timestamp.nanos) == (want["timestamp"]["sec"], want["timestamp"]["nsec"])
            spheres = [(s.pose.position.x, s.pose.position.y, s.pose.position.z, s.size.x, s.color.g) for s in e.spheres]
            assert spheres == [
                (w["pose"]["position"]["x"], w["pose"]["position"]["y"], w["pose"]["position"]["z"], w["size"]["x"], w["color"]["g"])
                for w in want["spheres"]
            ]
            assert [(t.text, t.pose.position.z, t.billboard) for t in e.texts] == [
                (w["text"], w["pose"]["position"]["z"], w["billboard"]) for w in want["texts"]
            ]


def test_protobuf_annotations_are_foxglove_image_annotations(tmp_path):
    reader_mod = pytest.importorskip("mcap.reader")
    decoder = pytest.importorskip("mcap_protobuf.decoder")
    foxglove = pytest.importorskip("foxglove_schemas_protobuf.ImageAnnotations_pb2")
    run("simulate", "--scene", "walk", "--frames", "20", "--out", tmp_path / "walk.bin")
    run("record", "--input", tmp_path / "walk.bin", "--out", tmp_path / "pb.mcap", "--log-format", "protobuf")
    with open(tmp_path / "pb.mcap", "rb") as f:
        reader = reader_mod.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        centres = {m.frame: m for _, _, _, m in reader.iter_decoded_messages(topics=["/primas/centres"])}
    with open(tmp_path / "pb.mcap", "rb") as f:
        reader = reader_mod.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        seen = 0
        for schema, _, message, decoded in reader.iter_decoded_messages(topics=["/camera2/centres"]):
            assert schema.name == "foxglove.ImageAnnotations" and schema.encoding == "protobuf"
            # Foxglove's own generated class reads the bytes as its message.
            theirs = foxglove.ImageAnnotations.FromString(message.data)
            frame = centres[seen]
            cam = {c.camera: c for c in frame.cameras}.get(2)
            want = list(zip(cam.x, cam.y)) if cam else []
            for points in (decoded.points[0], theirs.points[0]):
                assert [(p.x, p.y) for p in points.points] == want
                assert points.type == 1 and points.thickness == 4.0
                assert points.timestamp.seconds * 1_000_000 + points.timestamp.nanos // 1000 == frame.timestamp_us
            seen += 1
        assert seen == 20


def test_the_logs_summary_and_indexes_read_by_the_mcap_package(tmp_path):
    """The MCAP project's reader, CRCs checked, through the summary's chunk indexes (its
    seeking reader) and front to back (its stream reader): the same messages, and the
    statistics count them. The log is long enough for many chunks."""
    reader_mod = pytest.importorskip("mcap.reader")
    run("simulate", "--scene", "walk", "--frames", "1500", "--out", tmp_path / "walk.bin")
    run("record", "--input", tmp_path / "walk.bin", "--out", tmp_path / "walk.mcap")
    with open(tmp_path / "walk.mcap", "rb") as f:
        seeking = reader_mod.make_reader(f, validate_crcs=True)
        summary = seeking.get_summary()
        indexed = [(c.topic, m.sequence, m.log_time) for _, c, m in seeking.iter_messages(log_time_order=False)]
        metadata = {m.name: m.metadata for m in seeking.iter_metadata()}
    with open(tmp_path / "walk.mcap", "rb") as f:
        streamed = [
            (c.topic, m.sequence, m.log_time)
            for _, c, m in reader_mod.NonSeekingReader(f, validate_crcs=True).iter_messages()
        ]
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) >= 3
    assert indexed == streamed and len(streamed) == summary.statistics.message_count
    per_channel = {c.topic: summary.statistics.channel_message_counts[i] for i, c in summary.channels.items()}
    assert per_channel["/primas/centres"] == 1500
    assert [m.name for m in summary.metadata_indexes] == list(metadata) == ["primas.recording"]
