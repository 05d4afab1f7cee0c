"""Scene graphs: JSON form and its schema, the compact encoding's layout, graph equality for GRA, JSON-lines I/O."""

import copy
import json
from collections import Counter

import jsonschema
import numpy as np
import pytest

from gfvla_data.errors import GfvlaError
from gfvla_data.pipeline import analyze
from gfvla_data.scene_graph import (
    HO_RELATIONS,
    RELATIONS,
    SCHEMA_PATH,
    SCHEMA_VERSION,
    Edge,
    Node,
    SceneGraph,
    decode_edges,
    encode_graph,
    graphs_equal,
    make_encoding,
    read_graphs_jsonl,
    validate_graph_dict,
    write_graphs_jsonl,
)
from gfvla_reproduce.synthetic import SCENARIOS, make_demo


@pytest.fixture(scope="module")
def real_graphs() -> dict[str, list[SceneGraph]]:
    """Engine output on every synthetic scenario, with noise and dropped detections (masked nodes)."""
    return {s: analyze(make_demo(s, seed=2, noise_m=0.002, drop_rate=0.05).tracks).graphs for s in SCENARIOS}


def small_graph() -> SceneGraph:
    return SceneGraph(
        frame_index=12,
        timestamp=0.4,
        nodes=[
            Node("left_hand", "hand", "hand", (0.1, -0.2, 0.15, 0.0, 0.0, 0.5)),
            Node("right_hand", "hand", "hand", None),
            Node("red_cube", "object", "cube", (0.12, -0.19, 0.025, 0.0, 0.0, -1.25)),
            Node("blue_cuboid", "object", "cuboid", (-0.1, 0.14, 0.025, 0.0, 0.0, 0.0)),
        ],
        edges=[
            Edge("left_hand", "red_cube", "coupled_motion", 1.234567),
            Edge("red_cube", "blue_cuboid", "e_oo", None),
        ],
    )


def fails_validation(d, *needles) -> str:
    with pytest.raises(GfvlaError) as info:
        validate_graph_dict(d, where="graphs.jsonl:3")
    msg = str(info.value)
    assert "\n" not in msg and "graphs.jsonl:3" in msg and SCHEMA_VERSION in msg, msg
    for n in needles:
        assert n in msg, f"{n!r} not in {msg!r}"
    return msg


# ------------------------------------------------------------------------------------------------------------
# JSON form


def test_json_round_trip_exact_on_six_decimals():
    g = small_graph()
    d = json.loads(g.to_json())
    assert d["schema"] == SCHEMA_VERSION
    assert d["nodes"][1] == {
        "id": "right_hand",
        "kind": "hand",
        "label": "hand",
        "pose": None,
        "valid": False,
    }
    assert d["edges"][1]["mi"] is None
    back = SceneGraph.from_json(g.to_json())
    assert back == g
    assert not back.node("right_hand").valid and back.node("left_hand").valid


def test_json_round_trip_of_real_graphs(real_graphs):
    for graphs in real_graphs.values():
        for g in graphs[::7]:
            text = g.to_json()
            back = SceneGraph.from_json(text)
            assert back.to_json() == text  # stable after one trip
            assert back.edge_set() == g.edge_set() and back.frame_index == g.frame_index
            assert graphs_equal(back, g, position_tol_m=1e-5)
            for n, m in zip(g.nodes, back.nodes):
                assert n.valid == m.valid
                if n.valid:
                    np.testing.assert_allclose(m.pose, n.pose, atol=5e-7)


def test_nan_mi_is_written_as_null():
    g = small_graph()
    g.edges[0] = Edge("left_hand", "red_cube", "docked", float("nan"))
    d = json.loads(g.to_json())  # strict JSON: no NaN token
    assert d["edges"][0]["mi"] is None
    validate_graph_dict(d)


def test_schema_file_is_a_valid_schema():
    schema = json.loads(SCHEMA_PATH.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$id"] == SCHEMA_VERSION
    assert schema["properties"]["edges"]["items"]["properties"]["relation"]["enum"] == list(RELATIONS)


def test_real_graphs_validate_against_the_schema(real_graphs):
    validator = jsonschema.Draft202012Validator(json.loads(SCHEMA_PATH.read_text()))
    relations = Counter()
    masked = 0
    for scenario, graphs in real_graphs.items():
        assert [g.frame_index for g in graphs] == list(range(len(graphs)))
        for g in graphs:
            d = json.loads(g.to_json())  # what goes to disk
            errors = list(validator.iter_errors(d))
            assert not errors, f"{scenario} frame {g.frame_index}: {errors[0].message}"
            kinds = {n.id: n.kind for n in g.nodes}
            for e in g.edges:  # actor -> acted on
                relations[e.relation] += 1
                if e.relation in HO_RELATIONS:
                    assert (kinds[e.source], kinds[e.target]) == ("hand", "object")
                    assert e.mi is not None and e.mi >= 0
                else:
                    assert (kinds[e.source], kinds[e.target]) == ("object", "object") and e.source != e.target
            masked += sum(not n.valid for n in g.nodes)
        validate_graph_dict(json.loads(graphs[len(graphs) // 2].to_json()))
    assert set(relations) == set(RELATIONS), relations  # every relation type was exercised
    assert masked > 0  # and masked nodes too


def test_bad_relation():
    d = json.loads(small_graph().to_json())
    d["edges"][0]["relation"] = "holding"
    fails_validation(d, "edges/0/relation", "'holding'")


def test_missing_keys():
    d = json.loads(small_graph().to_json())
    del d["timestamp"]
    fails_validation(d, "<root>", "'timestamp'")
    d = json.loads(small_graph().to_json())
    del d["nodes"][2]["kind"]
    fails_validation(d, "nodes/2", "'kind'")
    d = json.loads(small_graph().to_json())
    del d["edges"][1]["mi"]
    fails_validation(d, "edges/1", "'mi'")


def test_wrong_pose_length_and_types():
    for pose in ([0.1, 0.2, 0.3], [0.0] * 7, [0.1, 0.2, 0.3, 0.0, 0.0, "0"]):
        d = json.loads(small_graph().to_json())
        d["nodes"][0]["pose"] = pose
        fails_validation(d, "nodes/0/pose")
    for change in (
        {"schema": "gfvla.scene_graph/2"},
        {"frame_index": -1},
        {"frame_index": 1.5},
        {"extra": 1},
    ):
        d = json.loads(small_graph().to_json())
        d.update(change)
        fails_validation(d)
    d = json.loads(small_graph().to_json())
    d["nodes"][3]["kind"] = "robot"
    fails_validation(d, "nodes/3/kind")


# ------------------------------------------------------------------------------------------------------------
# Compact encoding


def test_encoding_layout():
    g = small_graph()
    enc = make_encoding([n.id for n in g.nodes], max_entities=6)
    n = 6
    assert enc.size == 8 * n + 4 * n * n == 192
    assert make_encoding(range(12)).size == 672
    v = encode_graph(g, enc)
    assert v.dtype == np.float32 and v.shape == (192,)
    # Entity slots: x, y, z, sin(yaw), cos(yaw), valid, is_hand, is_object.
    np.testing.assert_allclose(v[0:8], [0.1, -0.2, 0.15, np.sin(0.5), np.cos(0.5), 1, 1, 0], rtol=1e-6)
    np.testing.assert_array_equal(v[8:16], [0, 0, 0, 0, 0, 0, 1, 0])  # masked hand: only its kind
    np.testing.assert_allclose(
        v[16:24], [0.12, -0.19, 0.025, np.sin(-1.25), np.cos(-1.25), 1, 0, 1], rtol=1e-6
    )
    np.testing.assert_array_equal(v[32:48], 0)  # padding slots
    # Adjacency: relation-major N x N blocks, row = source, column = target.
    adj = v[8 * n :]
    cm, eoo = RELATIONS.index("coupled_motion"), RELATIONS.index("e_oo")
    ones = np.flatnonzero(adj)
    assert sorted(ones) == sorted([cm * n * n + 0 * n + 2, eoo * n * n + 2 * n + 3])
    names = enc.names()
    assert len(names) == enc.size
    assert names[8 * n + cm * n * n + 2] == "coupled_motion.left_hand->red_cube"
    assert names[8 * n + eoo * n * n + 2 * n + 3] == "e_oo.red_cube->blue_cuboid"
    assert names[8 * 2 + 3] == "red_cube.sin_yaw" and names[8 * 5 + 7] == "pad5.is_object"


def test_encode_decode_round_trip_on_real_graphs(real_graphs):
    for graphs in real_graphs.values():
        enc = make_encoding([n.id for n in graphs[0].nodes], max_entities=8)
        for g in graphs:
            v = encode_graph(g, enc)
            assert decode_edges(v, enc) == g.edge_set()
            valid = v[: 8 * 8].reshape(8, 8)[:, 5]
            assert valid[: len(g.nodes)].tolist() == [float(nd.valid) for nd in g.nodes]


def test_encoding_refuses_unknown_nodes_and_too_many_entities():
    g = small_graph()
    with pytest.raises(GfvlaError, match="'blue_cuboid' is not in the encoding"):
        encode_graph(g, make_encoding(["left_hand", "right_hand", "red_cube"], max_entities=4))
    with pytest.raises(GfvlaError, match="4 entities but the encoding holds 3"):
        make_encoding([n.id for n in g.nodes], max_entities=3)


# ------------------------------------------------------------------------------------------------------------
# Graph equality (GRA)


def moved(g: SceneGraph, node_id: str, dxyz) -> SceneGraph:
    h = copy.deepcopy(g)
    for i, n in enumerate(h.nodes):
        if n.id == node_id:
            h.nodes[i] = Node(n.id, n.kind, n.label, tuple(np.add(n.pose, [*dxyz, 0, 0, 0])))
    return h


def test_equal_within_two_centimetres():
    g = small_graph()
    assert graphs_equal(g, moved(g, "red_cube", (0.0199, 0, 0)))
    assert not graphs_equal(g, moved(g, "red_cube", (0.0201, 0, 0)))
    assert graphs_equal(g, moved(g, "blue_cuboid", (0, 0, -0.0199)))
    # The distance is Euclidean: 1.5 cm on two axes is 2.1 cm.
    assert not graphs_equal(g, moved(g, "left_hand", (0.015, 0.015, 0)))
    assert graphs_equal(g, moved(g, "left_hand", (0.015, 0.015, 0)), position_tol_m=0.03)
    # Orientation is not compared.
    h = copy.deepcopy(g)
    h.nodes[0] = Node("left_hand", "hand", "hand", (0.1, -0.2, 0.15, 1.0, -1.0, 2.5))
    assert graphs_equal(g, h)


def test_different_edges_are_different_graphs():
    g = small_graph()
    for edges in (
        [Edge("left_hand", "red_cube", "docked", 1.0), Edge("red_cube", "blue_cuboid", "e_oo")],  # relation
        [
            Edge("left_hand", "red_cube", "coupled_motion"),
            Edge("blue_cuboid", "red_cube", "e_oo"),
        ],  # direction
        [Edge("left_hand", "red_cube", "coupled_motion")],  # one missing
        [
            Edge("left_hand", "blue_cuboid", "coupled_motion"),
            Edge("red_cube", "blue_cuboid", "e_oo"),
        ],  # target
    ):
        h = copy.deepcopy(g)
        h.edges = edges
        assert not graphs_equal(g, h) and not graphs_equal(h, g)
    h = copy.deepcopy(g)
    h.edges = [
        Edge(e.source, e.target, e.relation, 99.0) for e in reversed(g.edges)
    ]  # order and MI don't matter
    assert graphs_equal(g, h)


def test_masked_nodes_not_compared_but_identities_are():
    g = small_graph()
    h = copy.deepcopy(g)
    h.nodes[1] = Node("right_hand", "hand", "hand", (5.0, 5.0, 5.0, 0, 0, 0))  # masked in g, far away in h
    h.nodes[3] = Node("blue_cuboid", "object", "cuboid", None)  # present in g, masked in h
    assert graphs_equal(g, h) and graphs_equal(h, g)
    h = copy.deepcopy(g)
    h.nodes[1] = Node("right_hand", "object", "hand", None)  # a masked node still keeps its kind
    assert not graphs_equal(g, h)
    h = copy.deepcopy(g)
    h.nodes[3] = Node("green_prism", "object", "prism", (-0.1, 0.14, 0.025, 0, 0, 0))
    h.edges = [Edge("left_hand", "red_cube", "coupled_motion")]
    g2 = copy.deepcopy(g)
    g2.edges = list(h.edges)
    assert not graphs_equal(g2, h)  # same edges and poses, different entity


# ------------------------------------------------------------------------------------------------------------
# JSON lines


def test_jsonl_round_trip(tmp_path, real_graphs):
    graphs = real_graphs["two_hands"]
    p = tmp_path / "graphs.jsonl"
    write_graphs_jsonl(graphs, p)
    lines = p.read_text().splitlines()
    assert len(lines) == len(graphs)
    back = read_graphs_jsonl(p)
    assert [g.edge_set() for g in back] == [g.edge_set() for g in graphs]
    assert all(graphs_equal(a, b, position_tol_m=1e-5) for a, b in zip(back, graphs))
    assert not (tmp_path / "graphs.jsonl.partial").exists()


@pytest.mark.parametrize(
    "bad", ['{"frame_index": 2, "timestamp": 0.1', "[1, 2]", '{"timestamp": 0.1, "nodes": []}', "null"]
)
def test_corrupt_line_names_its_number(tmp_path, bad):
    good = small_graph().to_json()
    p = tmp_path / "graphs.jsonl"
    p.write_text("\n".join([good, "", bad, good]) + "\n")  # the blank line 2 is skipped, line 3 is corrupt
    with pytest.raises(GfvlaError) as info:
        read_graphs_jsonl(p)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{p}:3: not a scene-graph line"), msg
    assert "gfvla graph" in msg


def test_missing_jsonl(tmp_path):
    with pytest.raises(GfvlaError, match="cannot read scene graphs"):
        read_graphs_jsonl(tmp_path / "absent.jsonl")
