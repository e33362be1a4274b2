"""Typed run configuration: TOML file + dotted overrides, checked on load.

The package: :mod:`~commcp_runtime.config.run` (the run configuration, its loading and
overrides), :mod:`~commcp_runtime.config.sections` (the plain sections),
:mod:`~commcp_runtime.config.variants` and :mod:`~commcp_runtime.config.registry` (sections
of registered kinds: scene sources, model backends), :mod:`~commcp_runtime.config.toml`
(writing a configuration as TOML), :mod:`~commcp_runtime.config.help` (the keys' help).
"""

from commcp_runtime.config.bus import (
    BusConfig,
)
from commcp_runtime.config.run import (
    RETIRED_KEYS,
    RunConfig,
    build,
    import_plugins,
    load_config,
    read_config_file,
    to_dict,
    to_overrides,
)
from commcp_runtime.config.sections import (
    AgentConfig,
    CameraConfig,
    ConformalConfig,
    OutputConfig,
    RerunConfig,
    RobotsConfig,
    SimConfig,
    SuperviseConfig,
    TimeConfig,
)
from commcp_runtime.config.variants import (
    FileScene,
    MeshScene,
    ModelConfig,
    ModelsConfig,
    OracleModel,
    ProceduralScene,
    SceneConfig,
    TransformersModel,
)

__all__ = [
    "RETIRED_KEYS",
    "AgentConfig",
    "BusConfig",
    "CameraConfig",
    "ConformalConfig",
    "FileScene",
    "MeshScene",
    "ModelConfig",
    "ModelsConfig",
    "OracleModel",
    "OutputConfig",
    "ProceduralScene",
    "RerunConfig",
    "RobotsConfig",
    "RunConfig",
    "SceneConfig",
    "SimConfig",
    "SuperviseConfig",
    "TimeConfig",
    "TransformersModel",
    "build",
    "import_plugins",
    "load_config",
    "read_config_file",
    "to_dict",
    "to_overrides",
]
