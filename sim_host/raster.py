"""Which triangle each pixel sees, by OpenGL rasterization (moderngl on a headless EGL
context: Mesa's llvmpipe on a CPU, the driver's EGL on a GPU).

The ray caster of :mod:`sim_host.render` answers the same question by casting one ray per
pixel; here the triangles are drawn once with a depth test and each fragment writes its
triangle's index (``gl_PrimitiveID`` + 1, 0 where nothing is drawn). Everything else
(depth from the hit triangle's plane, colour, instance, surface) is the renderer's own
code, so a pixel whose triangle agrees gets a bit-identical depth; pixels on silhouettes
and where two faces touch can pick the other triangle (float32 vertex arithmetic against
the ray caster's float64 rays).

Pixel ``(u, v)`` of a frame is the pixel whose centre looks along ``((u - cx) / f,
(v - cy) / f, 1)`` (:func:`commcp_runtime.geometry.intrinsics`): the projection maps that
direction to window coordinates ``(u + 0.5, v + 0.5)``, GL's pixel centres, and framebuffer
row ``v`` is image row ``v``.

A GL context belongs to the thread that made it: drawing from another thread silently
returns wrong ids. The :class:`RasterPicker` therefore owns one thread that makes the
context (lazily, on first use, so after any fork) and draws every frame; :meth:`pick` may
be called from any thread and waits for it, and drawing on any other thread raises
:class:`RasterThreadError`.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from commcp_runtime.errors import CommCPError
from commcp_runtime.geometry import intrinsics

NEAR_M = 0.05  # nearer surfaces are clipped: the camera is 1.5 m up and keeps off walls
FAR_MARGIN = 2.0  # far plane = max_depth_m x this (beyond max_depth is a miss anyway)

_VERTEX = """
#version 330
uniform mat4 w2c;
uniform vec4 proj;  // 2f/W, 2(cx+0.5)/W - 1, 2f/H, 2(cy+0.5)/H - 1
uniform vec2 depth; // (far + near) / (far - near), 2 far near / (far - near)
in vec3 position;
void main() {
    vec4 c = w2c * vec4(position, 1.0);
    gl_Position = vec4(proj.x * c.x + proj.y * c.z, proj.z * c.y + proj.w * c.z, depth.x * c.z - depth.y, c.z);
}
"""

_FRAGMENT = """
#version 330
out uint id;
void main() { id = uint(gl_PrimitiveID) + 1u; }
"""


class Lens(Protocol):
    """What the picker needs of a camera (:class:`sim_host.render.Camera`)."""

    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def hfov_deg(self) -> float: ...
    @property
    def max_depth_m(self) -> float: ...


class RasterError(CommCPError):
    """No OpenGL context could be made (no EGL, no Mesa), or it cannot draw ids."""


class RasterThreadError(RasterError):
    """A frame was drawn off the thread that owns the GL context."""


def projection(width: int, height: int, hfov_deg: float) -> tuple[float, float, float, float]:
    """The clip-space x and y of a camera-frame point ``(X, Y, Z)`` are ``a X + b Z`` and
    ``c Y + d Z`` (w = Z): window x = ``f X / Z + cx + 0.5``, the same for y."""
    k = intrinsics(width, height, hfov_deg)
    f_x, c_x, f_y, c_y = k[0, 0], k[0, 2], k[1, 1], k[1, 2]
    return (2 * f_x / width, 2 * (c_x + 0.5) / width - 1, 2 * f_y / height, 2 * (c_y + 0.5) / height - 1)


class RasterPicker:
    """The triangle index each pixel sees (``miss_row`` where none), drawn by GL on the
    picker's own thread. Build once per mesh; any camera and pose."""

    def __init__(self, vertices: NDArray[np.float32], triangles: NDArray[np.integer], miss_row: int) -> None:
        self._vertices = np.ascontiguousarray(vertices, dtype="f4")
        self._triangles = np.ascontiguousarray(triangles, dtype="u4")
        self.miss_row = miss_row
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="raster")
        self._owner: int | None = None
        self._gl: dict[str, Any] = {}
        self._targets: dict[tuple[int, int], Any] = {}

    def start(self) -> str:
        """Make the context now (on the picker's thread); its renderer's name. Raises
        :class:`RasterError` with what to install when EGL is missing."""
        return str(self._pool.submit(self._context).result())

    def pick(self, w2c: NDArray[np.float64], camera: Lens) -> NDArray[np.int64]:
        """Triangle index per pixel, row-major (height x width flattened)."""
        if not self._gl:
            self.start()
        return self._pool.submit(self.draw, w2c, camera).result()

    def close(self) -> None:
        if self._gl:
            self._pool.submit(self._release).result()
        self._pool.shutdown(wait=True)

    def draw(self, w2c: NDArray[np.float64], camera: Lens) -> NDArray[np.int64]:
        """Draw one frame; only on the thread that owns the context."""
        if threading.get_ident() != self._owner:
            raise RasterThreadError("a raster frame was drawn off the GL context's thread (its ids would be wrong)")
        gl, far_m = self._gl, camera.max_depth_m * FAR_MARGIN
        fbo = self._target(camera.width, camera.height)
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        program = gl["program"]
        program["w2c"].write(np.ascontiguousarray(w2c.T, dtype="f4").tobytes())
        program["proj"].value = projection(camera.width, camera.height, camera.hfov_deg)
        program["depth"].value = ((far_m + NEAR_M) / (far_m - NEAR_M), 2 * far_m * NEAR_M / (far_m - NEAR_M))
        gl["vao"].render()
        ids = np.frombuffer(fbo.read(components=1, dtype="u4", attachment=0), dtype=np.uint32)
        tri = ids.astype(np.int64) - 1
        tri[ids == 0] = self.miss_row
        return tri

    def _context(self) -> str:
        if self._gl:
            return str(self._gl["name"])
        try:
            import moderngl

            ctx = moderngl.create_standalone_context(backend="egl")  # type: ignore[arg-type]
        except Exception as exc:  # moderngl/glcontext raise bare Exceptions for a missing EGL
            raise RasterError(
                f"sim.renderer = raster needs an OpenGL 3.3 context through EGL ({exc}); install Mesa "
                "(apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or pass --sim.renderer=raycast"
            ) from None
        ctx.enable(moderngl.DEPTH_TEST)
        program = ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        vbo = ctx.buffer(self._vertices.tobytes())
        ibo = ctx.buffer(self._triangles.tobytes())
        vao = ctx.vertex_array(program, [(vbo, "3f", "position")], index_buffer=ibo, index_element_size=4)
        self._owner = threading.get_ident()
        self._gl = {"ctx": ctx, "program": program, "vao": vao, "buffers": (vbo, ibo), "name": ctx.info["GL_RENDERER"]}
        return str(self._gl["name"])

    def _target(self, width: int, height: int) -> Any:
        if (width, height) not in self._targets:
            ctx = self._gl["ctx"]
            ids = ctx.renderbuffer((width, height), components=1, dtype="u4")
            self._targets[(width, height)] = ctx.framebuffer([ids], ctx.depth_renderbuffer((width, height)))
        return self._targets[(width, height)]

    def _release(self) -> None:
        for fbo in self._targets.values():
            fbo.release()
        self._targets.clear()
        self._gl["ctx"].release()
        self._gl.clear()
