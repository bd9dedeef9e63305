"""The viser 3D view the daemon shows beside its dashboard: base frame and grid, the boom in its
measured posture and a ghost of the planned one, the scan cloud, the planned spray path and the
thickness colours, with the live pose error as text.

viser runs its own server thread and port (brief §7), so this is a shell around it that defends
against each of its known pitfalls:

- it binds ``127.0.0.1`` unless told otherwise (viser has no authentication) and its share-URL
  request (a tunnel to a public server) is refused; the panel holds view toggles only, no machine
  controls;
- a busy port is an error, not a silent move to the next one: the port is probed before viser
  starts and the port viser actually bound is checked after (:class:`VizError`);
- clouds are subsampled to ``max_points`` and sent once as float32 offsets about a local origin
  (viser's default float16 turns 1234.567 m into 1235 m);
- every node has a fixed name and pose updates move existing nodes, so nothing piles up;
- the methods are thread-safe, and none but :meth:`SceneView.start` raises: a failed view is
  logged and must never stop the machine. Heavy preparation runs outside the lock, and
  :meth:`SceneView.update_pose` never waits for it: a pose that arrives while a cloud is being
  sent is kept (latest wins) and drawn as soon as the lock is free.
"""

from __future__ import annotations

import functools
import logging
import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Concatenate, ParamSpec

import numpy as np
import viser
from numpy.typing import NDArray

from daemon.kinematics.chain import Chain
from daemon.viz.prepare import (
    F64,
    U8,
    BoomPose,
    VizInputError,
    boom_poses,
    check_points,
    check_rows,
    colour_bar_html,
    cone_mesh,
    given_colours,
    height_colours,
    local_frame,
    path_drawing,
    scale_colours,
    subsample,
)
from daemon.viz.settings import VizConfig

log = logging.getLogger(__name__)

P = ParamSpec("P")

BOOM_COLOUR = (230, 120, 20)
GHOST_COLOUR = (120, 170, 230)
CONE_COLOUR = (90, 200, 255)
OBSTACLE_COLOUR = (255, 0, 200)  # magenta: what the boom keeps clear of and never sprays

# panel checkbox -> the node it shows or hides; the two surfaces are shown one at a time
SURFACES = {"cloud": "/cloud", "thickness": "/thickness"}
LAYERS = {**SURFACES, "obstacles": "/obstacles", "path": "/path", "ghost": "/ghost"}
LAYER_LABELS = {"cloud": "scan cloud", "thickness": "thickness", "obstacles": "obstacles",
                "path": "planned path", "ghost": "planned posture"}


class VizError(RuntimeError):
    """The 3D view could not start as asked (busy port, wrong port bound, bad host)."""


def _probe_port(host: str, port: int) -> None:
    """Raise VizError if (host, port) cannot be bound the way viser binds it (SO_REUSEADDR, every
    address the host resolves to)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise VizError(f"viser host {host!r} does not resolve: {exc}") from exc
    for family, kind, proto, _, addr in infos:
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(addr)
            except OSError as exc:
                raise VizError(
                    f"viser port {port} on {host} is busy ({exc.strerror}); viser would silently "
                    f"take another port, so the 3D view is not started: free the port or configure "
                    f"another one") from exc


def _errors(position_error_mm: float | None, angle_error_deg: float | None) -> str:
    """'36 mm, 1.45°', with a dash for an unknown value."""
    def num(v: float | None, fmt: str) -> str:
        return "—" if v is None or not np.isfinite(v) else format(v, fmt)

    return f"{num(position_error_mm, '.0f')} mm, {num(angle_error_deg, '.2f')}°"


def _refuse_share(*_: object, **__: object) -> None:
    log.warning("viser share-URL request refused: the 3D view stays on this machine")


@dataclass
class _Boom:
    """The nodes of one drawn posture."""

    links: viser.LineSegmentsHandle
    frames: viser.BatchedAxesHandle
    nozzle: viser.FrameHandle
    q: F64 | None = None  # the posture drawn, None while the default one is

    def move(self, q: F64, pose: BoomPose) -> None:
        self.q = q
        self.links.points = pose.segments
        self.frames.batched_wxyzs = pose.frame_wxyz
        self.frames.batched_positions = pose.frame_positions
        self.nozzle.wxyz = pose.nozzle_wxyz
        self.nozzle.position = pose.nozzle_position


def _guarded(method: Callable[Concatenate[SceneView, P], None]
             ) -> Callable[Concatenate[SceneView, P], None]:
    """Run a public method so that it never raises into the caller: failures are logged (a repeat of
    the same failure only at debug level, so a 10 Hz caller cannot flood the log)."""

    @functools.wraps(method)
    def wrapper(self: SceneView, *args: P.args, **kwargs: P.kwargs) -> None:
        try:
            method(self, *args, **kwargs)
        except Exception as exc:  # the view must never take the machine down
            self._report(method.__name__, exc)

    return wrapper


class SceneView:
    """The viser scene of one boom; see the module docstring for the guarantees."""

    def __init__(self, chain: Chain, host: str = "127.0.0.1", port: int = 8081,
                 settings: VizConfig | None = None) -> None:
        self.chain = chain
        self.host = host
        self.port = port
        self.settings = settings or VizConfig()
        self._lock = threading.RLock()
        self._server: viser.ViserServer | None = None
        self._bound_port: int | None = None
        self._nodes: dict[str, Any] = {}
        self._gui: dict[str, Any] = {}
        self._measured: _Boom | None = None
        self._ghost: _Boom | None = None
        self._pending_pose: tuple[Any, ...] | None = None
        self._slot = threading.Lock()  # guards _pending_pose only; never held across viser calls
        self._ghost_posture = False
        self._last_failure: str | None = None
        self.failures = 0
        """Calls that failed (logged, not raised)."""

    # ------------------------------------------------------------------ lifecycle
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self._bound_port or self.port}"

    @property
    def running(self) -> bool:
        return self._server is not None

    def start(self) -> None:
        """Start viser on exactly (host, port); port 0 takes any free port. Raises VizError."""
        with self._lock:
            if self._server is not None:
                return
            if not isinstance(self.port, int) or not 0 <= self.port <= 65535:
                raise VizError(f"viser port {self.port!r} is not a port number (0 to 65535)")
            if self.port:
                _probe_port(self.host, self.port)
            try:
                server = viser.ViserServer(host=self.host, port=self.port, label="shotcrete",
                                           verbose=False)
            except Exception as exc:
                raise VizError(f"viser did not start on {self.host}:{self.port}: {exc}") from exc
            bound = server.get_port()
            if self.port and bound != self.port:
                server.stop()
                raise VizError(f"viser bound port {bound} instead of {self.port} on {self.host} "
                               f"(the port was taken meanwhile, or _VISER_PORT_OVERRIDE is set); "
                               f"the 3D view is not started")
            try:
                self._build(server)
            except Exception as exc:
                server.stop()
                self._forget()
                raise VizError(f"viser scene could not be built: {exc}") from exc
            self._server = server
            self._bound_port = bound
            log.info("3D view at %s", self.url)

    @_guarded
    def stop(self) -> None:
        """Stop viser and free its port (idempotent)."""
        with self._lock:
            server, self._server = self._server, None
            self._forget()
            if server is not None:
                server.stop()

    def _forget(self) -> None:
        self._nodes.clear()
        self._gui.clear()
        self._measured = self._ghost = None

    # ------------------------------------------------------------------ scene
    def _build(self, server: viser.ViserServer) -> None:
        server.request_share_url = _refuse_share  # type: ignore[method-assign]
        server.gui.configure_theme(show_share_button=False)
        st = self.settings
        scene = server.scene
        scene.world_axes.visible = False
        self._add(scene.add_frame("/base", axes_length=1.0, axes_radius=0.04))
        self._add(scene.add_grid("/grid", st.grid_size_m, st.grid_size_m,
                                 cell_size=st.grid_cell_m, section_size=5.0 * st.grid_cell_m))
        rest = self.chain.clip(np.zeros(self.chain.n))
        pose = boom_poses(self.chain.frames(rest)[None])[0]
        self._measured = self._add_boom(scene, "/boom", pose, BOOM_COLOUR, 1.0)
        self._ghost = self._add_boom(scene, "/ghost", pose, GHOST_COLOUR, 0.35)
        self._add(scene.add_label("/boom/nozzle/label", "", position=(0.0, 0.0, 0.4)))
        # nothing is drawn as measured until a measurement arrives
        self._nodes["/boom"].visible = False
        self._nodes["/ghost"].visible = False

        gui = server.gui
        self._gui["pose"] = gui.add_markdown("**Live pose**  \nwaiting for the first measured pose")
        with gui.add_folder("Show"):
            for key, node in LAYERS.items():
                box = gui.add_checkbox(LAYER_LABELS[key], True)
                box.on_update(self._toggler(key, node))
                self._gui[key] = box
        self._gui["colour_bar"] = gui.add_html("", visible=False)
        gui.add_markdown("*View only: this page has no machine controls.*")

    def _add(self, handle: Any) -> Any:
        self._nodes[handle.name] = handle
        return handle

    def _add_boom(self, scene: viser.SceneApi, root: str, pose: BoomPose,
                  colour: tuple[int, int, int], opacity: float) -> _Boom:
        st = self.settings
        self._add(scene.add_frame(root, show_axes=False))
        links = self._add(scene.add_line_segments(
            f"{root}/links", pose.segments, colour, thickness=st.link_thickness_m))
        frames = self._add(scene.add_batched_axes(
            f"{root}/frames", pose.frame_wxyz, pose.frame_positions,
            axes_length=st.joint_axes_m, axes_radius=0.02))
        nozzle = self._add(scene.add_frame(
            f"{root}/nozzle", axes_length=st.nozzle_axes_m, axes_radius=0.03,
            wxyz=pose.nozzle_wxyz, position=pose.nozzle_position))
        vertices, faces = cone_mesh(st.cone_length_m, st.cone_half_angle_deg)
        self._add(scene.add_mesh_simple(f"{root}/nozzle/cone", vertices, faces, color=CONE_COLOUR,
                                        opacity=opacity if opacity < 1.0 else None, side="double"))
        return _Boom(links, frames, nozzle)

    def _toggler(self, key: str, node: str) -> Callable[[Any], None]:
        """A panel checkbox's callback (viser's thread pool): show or hide one group of nodes; the
        ghost only while a planned posture is known."""
        def toggle(_: Any) -> None:
            with self._holding():
                handle = self._nodes.get(node)
                box = self._gui.get(key)
                if handle is not None and box is not None:
                    handle.visible = bool(box.value) and (node != "/ghost" or self._ghost_posture)
        return toggle

    def _wanted(self, key: str) -> bool:
        box = self._gui.get(key)
        return box is None or bool(box.value)

    def _replace(self, name: str, handle: Any | None) -> None:
        """Register the node now under ``name`` (viser replaced any old one), or remove it."""
        if handle is None:
            old = self._nodes.pop(name, None)
            if old is not None:
                old.remove()
        else:
            self._nodes[name] = handle

    # ------------------------------------------------------------------ content
    @contextmanager
    def _holding(self) -> Iterator[viser.ViserServer | None]:
        """The view's lock, and on leaving it any pose that arrived meanwhile is drawn."""
        with self._lock:
            try:
                yield self._server
            finally:
                self._drain_pose()

    def _show_surface(self, key: str, name: str, points: F64, colours: U8) -> None:
        """Send a surface cloud (scan or thickness) once, float32 about its local origin, and make
        it the one surface layer shown: the two lie on the same rock and would hide each other."""
        origin, local = local_frame(points)
        with self._holding() as server:
            if server is None:
                return
            self._replace(name, server.scene.add_point_cloud(
                name, local, colours, point_size=self.settings.point_size_m, precision="float32",
                position=origin))
            for other, node in SURFACES.items():
                if node in self._nodes:
                    self._gui[other].value = other == key
                    self._nodes[node].visible = other == key

    @_guarded
    def show_cloud(self, points: F64, colors: F64 | None = None) -> None:
        """Show a scan (replacing the last): at most ``max_points`` of it, float32 about a local
        origin, coloured by height unless colours (floats in [0, 1] or integers 0–255) are given."""
        if self._server is None:
            return
        st = self.settings
        pts = check_points(points, "cloud")
        cols = None if colors is None else given_colours(colors, pts.shape[0])
        pick = subsample(pts.shape[0], st.max_points, st.subsample_seed)
        if pick is not None:
            pts = pts[pick]
            cols = None if cols is None else cols[pick]
        if cols is None:
            cols = height_colours(pts[:, 2], st.height_percentiles, st.height_colormap)
        self._show_surface("cloud", "/cloud", pts, cols)

    @_guarded
    def show_thickness(self, points: F64, thickness_mm: F64) -> None:
        """Show a thickness map (replacing the last) as points coloured on the configured fixed
        scale, NaN (not measured) grey, with its colour bar in the panel."""
        if self._server is None:
            return
        st = self.settings
        pts = check_points(points, "thickness points")
        t = np.asarray(check_rows(thickness_mm, pts.shape[0], "thickness_mm"), dtype=float)
        if t.ndim != 1:
            raise VizInputError(f"thickness_mm: expected a 1-D array, got shape {t.shape}")
        pick = subsample(pts.shape[0], st.max_points, st.subsample_seed)
        if pick is not None:
            pts, t = pts[pick], t[pick]
        cols = scale_colours(t, st.thickness_min_mm, st.thickness_max_mm, st.thickness_colormap)
        measured = np.isfinite(t)
        title = (f"Thickness, mean {np.mean(t[measured]):.0f} mm over {int(measured.sum())} "
                 f"measured points" if measured.any() else "Thickness: nothing measured")
        self._show_surface("thickness", "/thickness", pts, cols)
        with self._holding():
            bar = self._gui.get("colour_bar")
            if bar is not None:
                bar.content = colour_bar_html(title, st.thickness_min_mm, st.thickness_max_mm,
                                              "mm", st.thickness_colormap)
                bar.visible = True

    @_guarded
    def show_obstacles(self, points: F64) -> None:
        """Show the scan's obstacles (the duct, vehicles, people: replacing the last) in one
        colour; none given removes them."""
        if self._server is None:
            return
        st = self.settings
        pts = check_points(points, "obstacles", min_rows=0)
        pick = subsample(pts.shape[0], st.max_points, st.subsample_seed)
        pts = pts if pick is None else pts[pick]
        with self._holding() as server:
            if server is None:
                return
            if len(pts) == 0:
                self._replace("/obstacles", None)
                return
            origin, local = local_frame(pts)
            self._replace("/obstacles", server.scene.add_point_cloud(
                "/obstacles", local, np.tile(np.array(OBSTACLE_COLOUR, np.uint8), (len(local), 1)),
                point_size=1.5 * st.point_size_m, precision="float32", position=origin,
                visible=self._wanted("obstacles")))

    @_guarded
    def show_path(self, positions: F64, directions: F64, reachable: NDArray[np.bool_]) -> None:
        """Show the planned nozzle path (replacing the last): a polyline green where reachable and
        red where not, its points, and a few spray-direction marks."""
        if self._server is None:
            return
        st = self.settings
        pos = check_points(positions, "path positions")
        dirs = check_points(directions, "path directions")
        check_rows(dirs, pos.shape[0], "path directions")
        given = check_rows(reachable, pos.shape[0], "reachable")
        if given.dtype != np.bool_ or given.ndim != 1:
            raise VizInputError(f"reachable: expected a 1-D bool array, got {given.dtype} "
                                f"{given.shape}")
        d = path_drawing(pos, dirs, given.astype(np.bool_), st.spray_segment_m, st.spray_segments)
        with self._holding() as server:
            if server is None:
                return
            scene = server.scene
            self._replace("/path", scene.add_frame("/path", show_axes=False, position=d.origin,
                                                   visible=self._wanted("path")))
            self._replace("/path/line", scene.add_line_segments(
                "/path/line", d.line, d.line_colours, thickness=st.path_thickness_m)
                if len(d.line) else None)
            self._replace("/path/points", scene.add_point_cloud(
                "/path/points", d.points, d.point_colours, point_size=3.0 * st.path_thickness_m,
                precision="float32"))
            self._replace("/path/spray", scene.add_line_segments(
                "/path/spray", d.marks, d.mark_colours, thickness=0.5 * st.path_thickness_m)
                if len(d.marks) else None)

    # ------------------------------------------------------------------ live pose
    @_guarded
    def update_pose(self, q_measured: F64, q_planned: F64 | None, position_error_mm: float | None,
                    angle_error_deg: float | None) -> None:
        """Move the boom to the measured posture and the ghost to the planned one (hidden when
        None), and show the errors. Never waits: if another call holds the view, this pose is kept
        and drawn when that call finishes (only the latest pose is kept)."""
        with self._slot:
            self._pending_pose = (q_measured, q_planned, position_error_mm, angle_error_deg)
        while self._pending_pose is not None and self._lock.acquire(blocking=False):
            try:
                self._drain_pose()
            finally:
                self._lock.release()

    def _drain_pose(self) -> None:
        """Draw the pending pose, if any (caller holds the lock)."""
        with self._slot:
            args, self._pending_pose = self._pending_pose, None
        if args is None or self._server is None:
            return
        try:
            self._draw_pose(*args)
        except Exception as exc:
            self._report("update_pose", exc)

    def _joints(self, q: object, what: str) -> F64:
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.chain.n,):
            raise VizInputError(f"{what}: expected {self.chain.n} joint values, got shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise VizInputError(f"{what}: NaN or inf in {arr.tolist()}")
        return arr

    def _draw_pose(self, q_measured: F64, q_planned: F64 | None, position_error_mm: float | None,
                   angle_error_deg: float | None) -> None:
        assert self._server is not None and self._measured is not None and self._ghost is not None
        qm = self._joints(q_measured, "q_measured")
        qp = None if q_planned is None else self._joints(q_planned, "q_planned")
        moved = [(b, q) for b, q in ((self._measured, qm), (self._ghost, qp))
                 if q is not None and (b.q is None or not np.array_equal(b.q, q))]
        poses = boom_poses(self.chain.frames(np.stack([q for _, q in moved]))) if moved else []
        errors = _errors(position_error_mm, angle_error_deg)
        plan = "planned posture: ghost" if qp is not None else "no planned posture"
        tip = self._measured.nozzle.position if not moved or moved[0][0] is not self._measured \
            else poses[0].nozzle_position
        text = (f"**Live pose**  \nnozzle error {errors}  \n"
                f"nozzle at ({tip[0]:.2f}, {tip[1]:.2f}, {tip[2]:.2f}) m  \n{plan}")
        with self._server.atomic():
            for (boom, q), pose in zip(moved, poses, strict=True):
                boom.move(q, pose)
            self._nodes["/boom"].visible = True
            self._ghost_posture = qp is not None
            self._nodes["/ghost"].visible = qp is not None and self._wanted("ghost")
            label = self._nodes["/boom/nozzle/label"]
            if label.text != errors:
                label.text = errors
            if self._gui["pose"].content != text:
                self._gui["pose"].content = text

    # ------------------------------------------------------------------ failures
    def _report(self, where: str, exc: Exception) -> None:
        self.failures += 1
        message = f"3D view {where} failed: {exc}"
        if message != self._last_failure:
            log.warning(message, exc_info=not isinstance(exc, VizInputError))
            self._last_failure = message
        else:
            log.debug(message)
