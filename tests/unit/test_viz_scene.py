"""The viser view as the service uses it, on loopback and free ports: it serves its page on exactly
the asked port, refuses busy or moved ports, frees its port on stop, sends bounded float32 clouds,
updates poses without piling up nodes or buffered messages, and never raises on bad input."""

from __future__ import annotations

import socket
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import viser
from scipy.spatial import cKDTree
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from daemon.kinematics.chain import Chain
from daemon.viz.prepare import GREEN, GREY, RED
from daemon.viz.scene import SceneView, VizError
from daemon.viz.settings import VizConfig


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fetch(url: str) -> str:
    with urllib.request.urlopen(url, timeout=10) as r:
        assert r.status == 200
        return str(r.read().decode())


def node(view: SceneView, name: str) -> Any:
    assert view._server is not None
    return view._server.scene._handle_from_node_name[name]


def scene_size(view: SceneView) -> tuple[int, int]:
    """Scene nodes viser holds and messages it keeps for clients that join later."""
    assert view._server is not None
    buffer = view._server._websock_server._broadcast_buffer
    return len(view._server.scene._handle_from_node_name), len(buffer.message_from_id)


@pytest.fixture
def view(chain: Chain) -> Iterator[SceneView]:
    v = SceneView(chain, port=free_port())
    v.start()
    yield v
    v.stop()


def test_view_serves_its_page_on_the_asked_loopback_port(chain: Chain) -> None:
    port = free_port()
    v = SceneView(chain, port=port)
    v.start()
    try:
        assert v.url == f"http://127.0.0.1:{port}"
        assert v._server is not None and v._server.get_host() == "127.0.0.1"
        assert v._server.get_port() == port
        assert "<html" in fetch(v.url).lower()
    finally:
        v.stop()


def test_busy_port_is_an_error_and_nothing_starts_elsewhere(chain: Chain) -> None:
    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        v = SceneView(chain, port=port)
        with pytest.raises(VizError, match=f"port {port} on 127.0.0.1 is busy"):
            v.start()
        assert not v.running
        with pytest.raises(urllib.error.URLError):
            fetch(f"http://127.0.0.1:{port + 1}")


def test_port_moved_by_viser_is_refused_and_released(chain: Chain,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    asked, moved = free_port(), free_port()
    monkeypatch.setenv("_VISER_PORT_OVERRIDE", str(moved))
    v = SceneView(chain, port=asked)
    with pytest.raises(VizError, match=f"bound port {moved} instead of {asked}"):
        v.start()
    assert not v.running
    with pytest.raises(urllib.error.URLError):
        fetch(f"http://127.0.0.1:{moved}")


def test_a_bad_port_number_is_an_error(chain: Chain) -> None:
    with pytest.raises(VizError, match="not a port number"):
        SceneView(chain, port=70000).start()


def test_stop_frees_the_port_for_a_restart_even_with_a_browser_connected(chain: Chain) -> None:
    port = free_port()
    first = SceneView(chain, port=port)
    first.start()
    fetch(first.url)
    first.update_pose(chain.mid, None, 1.0, 1.0)
    browser = connect(f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol(f"viser-v{viser.__version__}")])
    assert len(browser.recv(timeout=10)) > 0  # the scene replayed to the new client
    first.stop()
    browser.close()
    first.stop()  # idempotent
    with pytest.raises(urllib.error.URLError):
        fetch(first.url)
    second = SceneView(chain, port=port)
    second.start()
    try:
        assert "<html" in fetch(second.url).lower()
    finally:
        second.stop()


def test_big_cloud_is_capped_and_sent_as_float32_keeping_millimetres_a_kilometre_out(
        view: SceneView) -> None:
    rng = np.random.default_rng(3)
    # a 40 m patch 1 km from the base, on a millimetre lattice
    pts = np.round(np.array([1000.0, 250.0, 30.0]) + rng.uniform(-20, 20, (400_000, 3)), 3)
    view.show_cloud(pts)
    cloud = node(view, "/cloud")
    assert cloud.precision == "float32" and cloud.points.dtype == np.float32
    assert len(cloud.points) == 300_000
    sent = np.asarray(cloud.position) + cloud.points.astype(np.float64)
    dist, idx = cKDTree(pts).query(sent)
    assert dist.max() < 1e-5  # every sent point is an input point to far better than 1 mm
    assert len(np.unique(idx)) == len(sent)
    view.show_cloud(pts)
    again = node(view, "/cloud")
    assert np.array_equal(again.points, cloud.points)  # the same subsample every time
    before = scene_size(view)
    view.show_cloud(pts)
    assert scene_size(view) == before  # replaced, not added
    assert view._server is not None
    kept = view._server._websock_server._broadcast_buffer.message_from_id.values()
    assert sum(type(m).__name__ == "PointCloudMessage" and getattr(m, "name", "") == "/cloud"
               for m in kept) == 1  # a client joining later is sent one cloud, not three


def test_given_cloud_colours_are_used_and_default_colours_follow_height(view: SceneView) -> None:
    pts = np.column_stack([np.zeros(100), np.zeros(100), np.linspace(0, 10, 100)])
    view.show_cloud(pts)
    c = node(view, "/cloud").colors
    assert not np.array_equal(c[0], c[-1])
    view.show_cloud(pts, np.tile([1.0, 0.0, 0.0], (100, 1)))
    assert np.array_equal(node(view, "/cloud").colors, np.tile([255, 0, 0], (100, 1)))


def test_many_pose_updates_move_the_boom_without_growing_the_scene(view: SceneView,
                                                                   chain: Chain) -> None:
    q0 = chain.mid.copy()
    view.update_pose(q0, q0, 10.0, 0.5)
    size = scene_size(view)
    rng = np.random.default_rng(0)
    for _ in range(300):
        q = chain.lower + rng.uniform(0, 1, chain.n) * chain.range
        view.update_pose(q, chain.mid, float(rng.uniform(0, 80)), float(rng.uniform(0, 3)))
    assert scene_size(view) == size
    assert view.failures == 0
    tip, _ = chain.nozzle(q)
    assert np.allclose(node(view, "/boom/nozzle").position, tip)
    assert np.allclose(node(view, "/boom/links").points[-1, 1], tip, atol=1e-4)
    assert np.allclose(node(view, "/ghost/nozzle").position, chain.nozzle(chain.mid)[0])
    assert node(view, "/boom").visible and node(view, "/ghost").visible
    view.update_pose(q, None, 12.0, 1.25)
    assert not node(view, "/ghost").visible
    assert node(view, "/boom/nozzle/label").text == "12 mm, 1.25°"
    view.update_pose(q, None, None, float("nan"))
    assert node(view, "/boom/nozzle/label").text == "— mm, —°"
    assert "nozzle error — mm, —°" in view._gui["pose"].content


def test_path_is_green_where_reachable_red_where_not_with_spray_marks(view: SceneView) -> None:
    n = 120
    pos = np.column_stack([np.full(n, 8.0), np.linspace(-4, 4, n), 4.0 + np.sin(np.linspace(0, 3, n))])
    dirs = np.tile([0.0, 0.0, 1.0], (n, 1))
    reach = np.ones(n, bool)
    reach[40:60] = False
    view.show_path(pos, dirs, reach)
    pts = node(view, "/path/points")
    assert np.array_equal(pts.colors[reach], np.tile(GREEN, (reach.sum(), 1)))
    assert np.array_equal(pts.colors[~reach], np.tile(RED, ((~reach).sum(), 1)))
    origin = node(view, "/path").position
    assert np.abs(origin + pts.points - pos).max() < 1e-5
    assert node(view, "/path/line").points.shape == (n - 1, 2, 3)
    marks = node(view, "/path/spray").points
    assert 0 < len(marks) <= VizConfig().spray_segments
    size = scene_size(view)
    view.show_path(pos[:1], dirs[:1], reach[:1])  # a single point: no polyline
    assert "/path/line" not in view._server.scene._handle_from_node_name  # type: ignore[union-attr]
    view.show_path(pos, dirs, reach)
    assert scene_size(view)[0] == size[0]


def test_thickness_is_coloured_with_a_colour_bar_and_takes_turns_with_the_scan(view: SceneView) -> None:
    pts = np.column_stack([np.linspace(0, 10, 4), np.zeros(4), np.full(4, 5.0)])
    view.show_cloud(pts)
    view.show_thickness(pts, np.array([0.0, 100.0, 200.0, np.nan]))
    th = node(view, "/thickness")
    assert np.array_equal(th.colors[3], GREY)
    assert len({tuple(c) for c in th.colors[:3]}) == 3
    bar = view._gui["colour_bar"]
    assert bar.visible and "mean 100 mm over 3 measured points" in bar.content
    assert not node(view, "/cloud").visible and th.visible  # one surface layer at a time
    assert not view._gui["cloud"].value and view._gui["thickness"].value
    view.show_cloud(pts)  # a new scan is shown in its turn
    assert node(view, "/cloud").visible and not node(view, "/thickness").visible


def test_bad_input_is_logged_never_raised_and_the_view_keeps_working(
        view: SceneView, chain: Chain, caplog: pytest.LogCaptureFixture) -> None:
    bad_cloud = np.zeros((10, 3))
    bad_cloud[2] = np.nan
    view.show_cloud(bad_cloud)
    view.show_cloud(np.zeros((10, 2)))
    view.show_cloud(np.zeros((10, 3)), np.zeros((9, 3)))
    view.show_path(np.zeros((5, 3)), np.zeros((4, 3)), np.ones(5, bool))
    view.show_path(np.zeros((5, 3)), np.zeros((5, 3)), np.ones(5))  # type: ignore[arg-type]
    view.show_thickness(np.zeros((5, 3)), np.zeros(6))
    view.update_pose(np.zeros(3), None, None, None)
    view.update_pose(np.full(chain.n, np.nan), None, None, None)
    assert view.failures == 8
    assert "q_measured: NaN or inf" in caplog.text
    assert "/cloud" not in view._server.scene._handle_from_node_name  # type: ignore[union-attr]
    view.update_pose(chain.mid, None, 5.0, 0.1)
    assert np.allclose(node(view, "/boom/nozzle").position, chain.nozzle(chain.mid)[0])


def test_calls_before_start_and_after_stop_do_nothing(chain: Chain) -> None:
    v = SceneView(chain, port=free_port())
    v.update_pose(chain.mid, None, 1.0, 1.0)
    v.show_cloud(np.zeros((10, 3)))
    v.stop()
    v.start()
    v.stop()
    v.show_path(np.zeros((3, 3)), np.ones((3, 3)), np.ones(3, bool))
    v.update_pose(chain.mid, chain.mid, 1.0, 1.0)
    assert v.failures == 0 and not v.running


def test_a_pose_arriving_while_the_view_is_busy_is_not_waited_for_and_latest_wins(
        view: SceneView, chain: Chain) -> None:
    q1, q2 = chain.lower + 0.25 * chain.range, chain.lower + 0.75 * chain.range
    view._lock.acquire()  # as a cloud being sent from a worker thread would
    try:
        caller = threading.Thread(target=lambda: [view.update_pose(q, None, 1.0, 1.0)
                                                  for q in (q1, q2)])
        caller.start()
        caller.join(timeout=30)
        assert not caller.is_alive()  # update_pose returned although the view was held
    finally:
        view._lock.release()
    view.show_cloud(np.ones((10, 3)))  # the next call to finish draws the pending pose
    assert np.allclose(node(view, "/boom/nozzle").position, chain.nozzle(q2)[0])


def test_concurrent_callers_leave_a_consistent_scene(view: SceneView, chain: Chain) -> None:
    view.update_pose(chain.mid, chain.mid, 1.0, 1.0)
    pts = np.random.default_rng(1).uniform(0, 10, (5000, 3))
    view.show_cloud(pts)
    size = scene_size(view)[0]

    def poses() -> None:
        for k in range(100):
            view.update_pose(chain.mid + 0.001 * k, chain.mid, float(k), 0.1)

    def clouds() -> None:
        for _ in range(5):
            view.show_cloud(pts)

    threads = [threading.Thread(target=f) for f in (poses, poses, clouds)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not any(t.is_alive() for t in threads)
    assert view.failures == 0
    assert scene_size(view)[0] == size


def test_panel_toggles_hide_and_show_their_layer_through_pose_updates(view: SceneView,
                                                                      chain: Chain) -> None:
    box = view._gui["ghost"]
    view.update_pose(chain.mid, chain.mid, 1.0, 1.0)
    assert node(view, "/ghost").visible
    box.value = False  # as the operator's click would set it, then viser runs the callbacks
    for cb in box._impl.update_cb:
        cb(None)
    assert not node(view, "/ghost").visible
    view.update_pose(chain.mid, chain.lower + 0.3 * chain.range, 1.0, 1.0)
    assert not node(view, "/ghost").visible
    box.value = True
    for cb in box._impl.update_cb:
        cb(None)
    assert node(view, "/ghost").visible
    view.update_pose(chain.mid, None, 1.0, 1.0)
    for cb in box._impl.update_cb:
        cb(None)
    assert not node(view, "/ghost").visible  # ticked, but no planned posture to show


def test_obstacles_are_drawn_in_their_colour_and_none_removes_them(view: SceneView) -> None:
    from daemon.viz.scene import OBSTACLE_COLOUR

    rng = np.random.default_rng(4)
    pts = rng.uniform([6, -2, 4], [14, 2, 6], (500, 3))
    view.show_obstacles(pts)
    cloud = node(view, "/obstacles")
    assert np.abs(cloud.position + cloud.points - pts).max() < 1e-5
    assert np.array_equal(cloud.colors, np.tile(OBSTACLE_COLOUR, (500, 1)))
    view.show_obstacles(np.zeros((0, 3)))
    assert "/obstacles" not in view._server.scene._handle_from_node_name  # type: ignore[union-attr]
    view.show_obstacles(np.array([[1.0, 2.0, np.nan]]))  # logged, not raised; nothing drawn
    assert "/obstacles" not in view._server.scene._handle_from_node_name  # type: ignore[union-attr]
