"""``mvskit.dynamic_tnt``: ICG-MVSNet's dynamic-consistency fusion on Tanks and Temples."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, SerializerFunctionWrapHandler, model_serializer, model_validator
from torch import Tensor

from mvskit.fusion.consistency import ConsistencyLevels
from mvskit.fusion.dynamic import DynamicFuser, DynamicSettings
from mvskit.fusion.tnt_scenes import SCENES, match_scene, scene_settings
from mvskit.kernel.interfaces.fuser import FusionView

#: ``scene`` value that takes the scene from each fused folder's name
AUTO = "auto"


class DynamicTnTFuser(DynamicFuser):
    """Dynamic consistency with the linear relative schedule and per-scene settings.

    Levels ``start..10`` with ``i * dist_base`` pixels and ``i * rel_diff_base`` relative
    depth; no high-confidence override. ``scene`` selects the official per-scene values
    (intermediate and advanced sets); settings given next to it override them.
    ``scene: auto`` takes the scene from the name of each scene folder fused (matched
    case-insensitively; see :meth:`for_scene`). Without a scene, ``conf`` must be given and
    the other levels default to D2HC-RMVSNet's 2..10, 1/4 px and 1/1300.
    """

    class Config(DynamicSettings):
        type: Literal["mvskit.dynamic_tnt"] = "mvskit.dynamic_tnt"
        scene: str | None = Field(
            None, description="official per-scene preset, e.g. Horse; auto: from each scan's name"
        )
        confidence: Literal["auto", "given", "stage_product", "last_stage"] = Field(
            "auto",
            description="what is thresholded: the product of the stage confidences "
            "(stage_product), the last stage (last_stage), the view's confidence as saved "
            "(given), or auto: the product when stage confidences exist, else as saved",
        )

        @model_validator(mode="before")
        @classmethod
        def _scene_defaults(cls, data: Any) -> Any:
            if not isinstance(data, dict):
                return data
            scene = data.get("scene")
            if scene == AUTO:
                return data
            if scene is not None:
                return {**scene_settings(scene), **data}
            if "conf" not in data:
                raise ValueError(
                    "mvskit.dynamic_tnt needs a scene (e.g. scene: Horse) or an explicit conf"
                )
            defaults = {"start_level": 2, "dist_base": 1 / 4, "rel_diff_base": 1 / 1300}
            return {**defaults, **data}

        @model_serializer(mode="wrap")
        def _leave_scene_values_to_the_scene(
            self, handler: SerializerFunctionWrapHandler
        ) -> dict[str, Any]:
            # a dump names the scene and only the settings that differ from its preset, so
            # that loading it, or loading it with another scene, takes that scene's values
            data = handler(self)
            if self.scene == AUTO:
                # only what was given next to auto: the rest comes from each scene's preset
                return {k: v for k, v in data.items() if k in self.model_fields_set or k == "type"}
            if self.scene is not None:
                for key, value in scene_settings(self.scene).items():
                    if key in data and data[key] == value:
                        del data[key]
            return data

    config: Config
    schedule = "linear"

    def for_scene(self, name: str) -> DynamicTnTFuser:
        """With ``scene: auto``, a fuser with the official settings of the scene ``name``
        (settings given next to ``auto`` still override them); otherwise this fuser."""
        if self.config.scene != AUTO:
            return self
        scene = match_scene(name)
        if scene is None:
            raise ValueError(
                f"mvskit.dynamic_tnt with scene: auto: scene folder {name!r} is not a Tanks "
                f"and Temples scene (known: {', '.join(SCENES)}); name the scene "
                f"(scene=Horse) or give conf, start_level, dist_base and rel_diff_base"
            )
        given = self.config.model_dump(include=self.config.model_fields_set)
        config = type(self.config).model_validate({**given, "scene": scene})
        return type(self)(config, device=self.device)

    def levels(self, num_sources: int) -> ConsistencyLevels:
        if self.config.scene == AUTO:
            raise ValueError(
                "mvskit.dynamic_tnt with scene: auto has no settings until it knows the "
                "scene: call for_scene(name) first (fuse_to_ply and the CLI do)"
            )
        return super().levels(num_sources)

    def confidence(self, view: FusionView, where: str) -> Tensor:
        mode = self.config.confidence
        stages = view.stage_confidences
        if mode == "given" or (stages is None and mode in ("auto", "last_stage")):
            return view.confidence
        if stages is None:
            raise ValueError(
                f"{where}: confidence 'stage_product' needs per-stage confidences, and this "
                f"view has only its saved confidence (use confidence: given when that map "
                f"already is the product, as the official ICG-MVSNet writer saves it)"
            )
        if mode == "last_stage":
            return stages[-1]
        product = stages[0].float()
        for s in range(1, stages.shape[0]):  # float32, left to right
            product = product * stages[s].float()
        return product
