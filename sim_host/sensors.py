"""What a robot senses: rendered frames plus the semantic sensor's object list."""

from __future__ import annotations

from dataclasses import dataclass

from commcp_runtime.config import CameraConfig
from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import CameraSpec, ObjectInfo
from sim_host.render import Camera, Frame, Picker, TriangleRenderer, pixel_counts
from sim_host.sources import Renderer, WorldModel
from sim_host.world.model import Scene


@dataclass(frozen=True)
class Sensing:
    frame: Frame
    visible: tuple[ObjectInfo, ...]


def camera_of(cfg: CameraConfig) -> Camera:
    return Camera(cfg.width, cfg.height, cfg.hfov_deg, cfg.height_m, cfg.tilt_deg, cfg.max_depth_m)


def camera_spec(cfg: CameraConfig) -> CameraSpec:
    return CameraSpec(
        width=cfg.width,
        height=cfg.height,
        hfov_deg=cfg.hfov_deg,
        height_m=cfg.height_m,
        tilt_deg=cfg.tilt_deg,
        max_depth_m=cfg.max_depth_m,
    )


class Sensors:
    """Renders a robot's view and lists the objects it sees (>= ``min_pixels`` pixels).

    ``min_pixels`` defaults to 0.1 % of the image (77 pixels at 320x240), so a sliver at
    the image border does not count as a sighting.
    """

    def __init__(
        self,
        scene: Scene,
        camera: Camera,
        min_pixels: int | None = None,
        *,
        renderer: Renderer | None = None,
        listed: frozenset[int] | None = None,
    ) -> None:
        """``renderer``: the world's (default: the box renderer of ``scene``); ``listed``:
        the instance ids that may be listed (default: every object of ``scene``)."""
        self.renderer: Renderer = renderer if renderer is not None else TriangleRenderer.from_scene(scene)
        self.camera = camera
        self.min_pixels = min_pixels or max(8, camera.width * camera.height // 1000)
        allowed = listed if listed is not None else frozenset(o.instance_id for o in scene.objects)
        self._objects = {o.instance_id: o for o in scene.objects if o.instance_id in allowed}

    @classmethod
    def of_world(cls, world: WorldModel, camera: Camera, picker: Picker | None = None) -> Sensors:
        """The world's sensors; ``picker`` (``raster`` / ``raycast``) re-picks a triangle
        renderer's method (a source's own renderer is used as it is)."""
        renderer = world.renderer
        if picker is not None and isinstance(renderer, TriangleRenderer):
            renderer = renderer.with_picker(picker)
        return cls(world.scene, camera, renderer=renderer, listed=world.listed)

    def start(self) -> str:
        """Set the renderer up now (so a missing OpenGL fails before the episode); what draws."""
        return self.renderer.start() if isinstance(self.renderer, TriangleRenderer) else type(self.renderer).__name__

    def close(self) -> None:
        if isinstance(self.renderer, TriangleRenderer):
            self.renderer.close()

    def sense(self, pose: Pose2D) -> Sensing:
        frame = self.renderer.render(pose, self.camera)
        counts = pixel_counts(frame.instance_ids)
        visible = tuple(
            self._info(iid, n) for iid, n in sorted(counts.items()) if n >= self.min_pixels and iid in self._objects
        )
        return Sensing(frame, visible)

    def _info(self, instance_id: int, pixels: int) -> ObjectInfo:
        obj = self._objects[instance_id]
        x, y, z = obj.position
        return ObjectInfo(
            instance_id=instance_id,
            category=obj.category,
            colour=obj.colour,
            position=(round(x, 3), round(y, 3), round(z, 3)),
            room=obj.room,
            state=obj.state,
            pixels=pixels,
        )
