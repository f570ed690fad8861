"""The scene nodes (stream thread only): one viser node per thing shown, made once per scene and
then only updated, inside `server.atomic()` so a browser gets a frame whole.

  /walls             the domain's closed faces (line segments)
  /flow/water        the water particles, coloured by speed (point cloud)
  /flow/surface      3D: the water's surface, a mesh built from them (surface.py), in their place or beside
  /flow/trails       2D: the trajectories, an image in the plane (drawing.TrailCanvas)
  /flow/eddies       every eddy as a circle (one line-segment node); 3D: every ring as a loop
  /flow/smoke        the smoke's density image, in the plane; 3D: its Gaussian splats (splats.py)
  /flow/fire         the fire particles, in the core's palette (point cloud); 3D: their splats
  /obstacles/<uid>   each obstacle's mesh, at its pose

The viewer benchmark counts a message that updates a node under /flow/ as a frame. `frame_bytes`
counts the arrays a frame sent (the surface's apart: it has its own cap), which the stream paces
its frames by (frame.STREAM_BYTE_RATE).
"""

from __future__ import annotations

import numpy as np
import trimesh

from . import drawing as dr
from .data import DisplaySettings, Frame, ObstacleView, SceneInfo
from .live_panel import BuildNote, LivePanel
from .splats import SLICE_RGB, SMOKE_RGB, SplatBuffer, Splats, layer_opacity, ring_loops, split_budget
from .surface import SURFACE_COLOUR, SURFACE_OPACITY

TRAIL_EVERY = 3  # 2D: one particle in this many (by id) draws its trajectory
# 2D: the trails are drawn and sent on every TRAIL_FRAMES-th frame, each segment spanning those frames
# and the fade per draw that many frames' worth, so a trail is as long: drawing the trails and
# encoding their image were the stream thread's largest cost (0.13 of a core at 30 frames/s,
# py-spy on channel-circle), and trails at 15 a second look the same
TRAIL_FRAMES = 2


class SceneNodes:
    """The scene nodes of the running scene, and the live panel beside them."""

    def __init__(self, server, display: DisplaySettings, note: BuildNote, surface=None):
        self.server = server
        self.display = display
        self.surface = surface  # the SurfaceWorker (surface.py) that builds 3D water's surfaces; None: none
        self.surface_shown: int | None = None  # the number of the surface the mesh node holds
        self.gen = None
        self.nodes: dict[str, object] = {}
        self.meshes: dict[int, tuple] = {}
        self.splat_buffers: dict[str, SplatBuffer] = {}  # 3D smoke's and fire's, a fixed size each
        self.canvas: dr.TrailCanvas | None = None
        self.trail_state = None  # (serial, step) of the frame the trails were last drawn at
        self.trail_frames = 0  # frames shown since
        self.frame_bytes = 0  # the arrays the last frame sent, bytes
        self.panel = LivePanel(server, note)

    # scene (re)build

    def build(self, info: SceneInfo) -> None:
        scene = self.server.scene
        for handle in self.nodes.values():
            handle.remove()
        for handle, _ in self.meshes.values():
            handle.remove()
        self.nodes, self.meshes, self.splat_buffers = {}, {}, {}
        self.surface_shown = None
        self.gen = info.gen
        view = info.view
        scene.set_up_direction(view.up)
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = view.position, view.look_at, view.up_vector
        cam.fov = view.fov
        for client in self.server.get_clients().values():
            try:
                client.camera.up_direction = view.up_vector
                client.camera.position = view.position
                client.camera.look_at = view.look_at
                client.camera.fov = view.fov
            except Exception:
                pass  # a client that has not reported its camera yet gets the initial one
        walls = dr.wall_segments(info.lower, info.upper, info.open_faces)
        if len(walls):
            width = 0.004 * info.min_extent if info.dimension == 3 else 0.01 * info.min_extent
            self.nodes["walls"] = scene.add_line_segments("/walls", walls, dr.WALL_COLOUR, thickness=width)
        if info.dimension == 2:
            self.canvas = dr.TrailCanvas(info.lower, info.upper)
            self.trail_state = None
        else:
            self.canvas = None
        self.panel.build_charts(info)

    # per frame

    def show(self, frame: Frame, info: SceneInfo) -> None:
        if frame.gen != self.gen:
            self.build(info)
        d = self.display
        scene = self.server.scene
        self.frame_bytes = 0
        with self.server.atomic():
            self._water(frame, info, d, scene)
            self._eddies(frame, info, d, scene)
            self._smoke(frame, info, d, scene)
            self._fire(frame, info, d, scene)
            self._obstacles(frame, info, d, scene)
            if "walls" in self.nodes:
                self.nodes["walls"].visible = d.walls
        # send the frame now rather than at viser's next 1/60 s window, where a late frame and the
        # next one would share a window and the older be superseded, unseen
        self.server.flush()
        if frame.measures is not None:
            self.panel.record(frame.measures)

    def _sending(self, *arrays) -> None:
        self.frame_bytes += sum(int(np.asarray(a).nbytes) for a in arrays)

    def _water(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> None:
        if frame.water_pos is None:
            for key in ("water", "trails", "surface"):
                if key in self.nodes:
                    self.nodes[key].visible = False
            return
        n, dim = frame.water_pos.shape
        # the points stand in for a surface that is not there (yet, or cannot be built); hidden
        # behind one, they are not sent
        hidden = self._surface(frame, info, d, scene) and d.water_display == "surface"
        colours = dr.speed_colours(frame.water_speed, info.speed_scale)
        pts = np.zeros((n, 3), np.float32)
        pts[:, :dim] = frame.water_pos
        size = d.point_scale * info.spacing * (0.35 if dim == 2 else 0.9)
        if dim == 2:
            pts[:, 2] = 0.002 * info.min_extent  # above the trails
        else:
            pts = dr.to_float16(pts)  # the cloud's precision, converted here without the GIL
        node = self.nodes.get("water")
        if not hidden:
            self._sending(pts, colours)
        if node is None:
            self.nodes["water"] = scene.add_point_cloud(
                "/flow/water", pts, colours, point_size=size, point_shape="circle",
                precision="float32" if dim == 2 else "float16", point_shading="flat" if dim == 2 else "gradient",
                visible=d.particles and not hidden)
        elif hidden:
            node.visible = False
        else:
            node.points = pts
            node.colors = colours
            node.point_size = size
            node.visible = d.particles
        if dim == 2 and self.canvas is not None:
            self._trails(frame, info, d, scene, colours)

    def _surface(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> bool:
        """3D water's surface: this frame's particles go to the surface's worker, and its latest
        surface of this session (and since its last reset) is shown. True when one is shown."""
        node = self.nodes.get("surface")
        latest = None
        if self.surface is not None and info.dimension == 3 and d.water_display != "points":
            self.surface.submit(frame.gen, frame.serial, frame.step, frame.water_pos, info.spacing)
            latest = self.surface.latest()
            if latest is not None and (latest.gen, latest.serial) != (frame.gen, frame.serial):
                latest = None  # an older session's surface, or from before a reset or a rollback
        if latest is None or latest.mesh is None:
            if node is not None:
                node.visible = False
            return False
        vertices, faces = latest.mesh
        if node is None:
            # lit (standard material, smooth normals the browser computes), translucent and seen
            # from both sides (surface.py's colour): the obstacles show through
            self.nodes["surface"] = scene.add_mesh_simple(
                "/flow/surface", vertices, faces, color=SURFACE_COLOUR, opacity=SURFACE_OPACITY, flat_shading=False,
                side="double", cast_shadow=False, receive_shadow=False)
        else:
            if self.surface_shown != latest.number:  # updated in place: the browser reuses its buffers
                node.vertices = vertices
                node.faces = faces
            node.visible = True
        self.surface_shown = latest.number
        return True

    def _trails(self, frame, info, d, scene, colours) -> None:
        state = (frame.serial, frame.step)
        node = self.nodes.get("trails")
        if not d.trails:
            if node is not None:
                node.visible = False
            self.canvas.clear()
            self.trail_state = None
            return
        if state == self.trail_state:
            return
        self.trail_frames += 1
        first = self.trail_state is None or state[0] != self.trail_state[0]
        if first:
            self.canvas.clear()  # a reset or a rollback: start over
        if first or self.trail_frames >= TRAIL_FRAMES:
            # every TRAIL_EVERY-th particle (by id) draws its trajectory: all of them would fill
            # the channel solid, as the particles do
            some = frame.water_ids % TRAIL_EVERY == 0
            trail_colours = (colours[some].astype(np.float32) * 0.75).astype(np.uint8)  # darker than the points
            self.canvas.draw(frame.water_ids[some], frame.water_pos[some], trail_colours, d.trail_length / TRAIL_FRAMES)
            self.trail_state = state
            self.trail_frames = 0
            self._plane_image("trails", self.canvas.image(), info, scene, depth=0.002, quality=80, visible=True)

    def _eddies(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> None:
        node = self.nodes.get("eddies")
        if frame.rings is not None:
            nodes, ring_start, gamma, fixed, strength, axis = frame.rings
            segs, cols = ring_loops(nodes, ring_start, gamma, fixed, strength, up=axis)
        elif frame.eddies is not None:
            centres, radius, omega, fixed, strength = frame.eddies
            segs, cols = dr.eddy_segments(centres, radius, omega, fixed, z=0.001, strength=strength)
        else:
            return
        if len(segs) == 0:
            if node is not None:
                node.visible = False
            return
        self._sending(segs, cols)
        if node is None:
            self.nodes["eddies"] = scene.add_line_segments("/flow/eddies", segs, cols, thickness=2.0,
                                                           thickness_units="screen")
        else:
            node.points = segs
            node.colors = cols
            node.visible = d.eddies

    def _smoke(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> None:
        if info.dimension == 3:
            s = frame.smoke_splats
            if s is not None:
                self._splats("smoke", s, SMOKE_RGB, layer_opacity("smoke", s, info.scene), info, d, scene, d.smoke)
            elif "smoke" in self.nodes:  # the layer hidden: no splats were made (frame.py)
                self.nodes["smoke"].visible = False
            self._density_slice(frame, info, scene)
            return
        if frame.smoke_image is None:  # no smoke, or its layer hidden: then no image was made (frame.py)
            node = self.nodes.get("smoke")
            if node is not None:
                node.visible = False
            return
        self._plane_image("smoke", frame.smoke_image, info, scene, depth=0.001, quality=85, visible=d.smoke)

    def _density_slice(self, frame: Frame, info: SceneInfo, scene) -> None:
        """3D smoke's density grid through the middle of its depth: its cells that hold smoke, each a
        splat of SLICE_RGB a cell wide in that plane (frame.density_slice), in a buffer of one splat
        per cell of the slice (a fixed size: refilled in place)."""
        node = self.nodes.get("slice")
        if frame.density_slice is None:
            if node is not None:
                node.visible = False
            return
        centres, alpha, side, cells = frame.density_slice
        buf = self.splat_buffers.get("slice")
        if buf is None or buf.budget != cells:
            buf = self.splat_buffers["slice"] = SplatBuffer(cells)
        data = buf.fill(centres, np.full(len(centres), 0.6 * side, np.float32), SLICE_RGB, alpha)
        self._sending(data)
        if node is None:
            zeros = np.zeros((cells, 3), np.float32)
            node = self.nodes["slice"] = scene.add_gaussian_splats(
                "/flow/slice", centers=zeros, covariances=np.zeros((cells, 3, 3), np.float32), rgbs=zeros,
                opacities=np.zeros((cells, 1), np.float32))
        node.buffer = data
        node.visible = True

    def _plane_image(self, name: str, image, info: SceneInfo, scene, depth: float, quality: int, visible: bool) -> None:
        """Show an image (row 0 at the top of the domain) in the plane, just below z = 0 by `depth`
        times the domain's smallest extent; made once, then only its pixels change."""
        image = np.ascontiguousarray(image[::-1])  # viser draws an image's row 0 at -y
        self._sending(image)  # its pixels: more than the JPEG it is sent as
        node = self.nodes.get(name)
        if node is None:
            centre, w, h = dr.plane_pose(info.lower, info.upper, -depth * info.min_extent)
            self.nodes[name] = scene.add_image(f"/flow/{name}", image, w, h, position=centre, format="jpeg",
                                               jpeg_quality=quality, cast_shadow=False, receive_shadow=False)
        else:
            node.image = image
            node.visible = visible

    def _splats(self, name: str, s: Splats, rgb, alpha, info: SceneInfo, d: DisplaySettings, scene,
                visible: bool) -> None:
        """3D smoke or fire as Gaussian splats: one node of a fixed size (its share of the budget),
        made once and then refilled in place (a buffer of another size would rebuild it in the
        browser); a frame made before the budget changed may hold more, and gets a buffer its size."""
        node = self.nodes.get(name)
        if not visible:  # a hidden layer's splats are not sent
            if node is not None:
                node.visible = False
            return
        budgets = dict(zip(("smoke", "fire"), split_budget(d.splat_budget, "smoke" in info.models, "fire" in info.models)))
        size = max(budgets[name], len(s.amount))
        buf = self.splat_buffers.get(name)
        if buf is None or buf.budget != size:
            buf = self.splat_buffers[name] = SplatBuffer(size)
        data = buf.fill(s.centres, s.size, rgb, alpha)
        self._sending(data)
        if node is None:
            zeros = np.zeros((size, 3), np.float32)
            node = self.nodes[name] = scene.add_gaussian_splats(
                f"/flow/{name}", centers=zeros, covariances=np.zeros((size, 3, 3), np.float32), rgbs=zeros,
                opacities=np.zeros((size, 1), np.float32))
        node.buffer = data  # one message; the same size: the browser refills its textures in place
        node.visible = True

    def _fire(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> None:
        node = self.nodes.get("fire")
        if frame.fire_splats is not None:
            s = frame.fire_splats
            self._splats("fire", s, s.colours, layer_opacity("fire", s, info.scene), info, d, scene, d.fire)
            return
        if frame.fire_pos is None:
            if node is not None:
                node.visible = False
            return
        n, dim = frame.fire_pos.shape
        pts = np.zeros((n, 3), np.float32)
        pts[:, :dim] = frame.fire_pos
        pts[:, 2] = 0.003 * info.min_extent if dim == 2 else pts[:, 2]
        self._sending(pts, frame.fire_colours)
        fire = info.scene.models_params.get("fire")
        size = (0.5 * fire.radius if fire is not None else 0.01 * info.min_extent) * d.point_scale
        if node is None:
            self.nodes["fire"] = scene.add_point_cloud("/flow/fire", pts, frame.fire_colours, point_size=size,
                                                       point_shape="circle", point_shading="flat", precision="float32")
        else:
            node.points = pts
            node.colors = frame.fire_colours
            node.visible = d.fire

    def _obstacles(self, frame: Frame, info: SceneInfo, d: DisplaySettings, scene) -> None:
        want = {o.uid: o for o in frame.obstacles}
        for uid in list(self.meshes):
            if uid not in want:
                self.meshes.pop(uid)[0].remove()
        for uid, o in want.items():
            pose = (o.position, o.wxyz, o.scale)
            if uid not in self.meshes:
                mesh = o.mesh.copy()
                colour = dr.OBSTACLE_2D if info.dimension == 2 else dr.OBSTACLE_3D
                mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=np.array([*colour, 255], np.uint8))
                handle = scene.add_mesh_trimesh(f"/obstacles/{uid}", mesh, scale=self._mesh_scale(o, info),
                                                position=o.position, wxyz=o.wxyz)
                self.meshes[uid] = (handle, pose)
            else:
                handle, old = self.meshes[uid]
                if old != pose:
                    handle.position = o.position
                    handle.wxyz = o.wxyz
                    handle.scale = self._mesh_scale(o, info)
                    self.meshes[uid] = (handle, pose)
            handle.visible = d.obstacles

    @staticmethod
    def _mesh_scale(o: ObstacleView, info: SceneInfo):
        """3D: the obstacle's scale. 2D: flattened to a thin slab around z = 0, so that it shows its
        z = 0 section (what the water meets) from above, just over the particles."""
        if info.dimension == 3:
            return o.scale
        lo, hi = o.mesh.bounds
        depth = max(float(hi[2] - lo[2]), 1e-12)
        return (o.scale, o.scale, 0.008 * info.min_extent / depth)
