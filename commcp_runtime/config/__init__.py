"""Typed run configuration: TOML file + dotted overrides, checked on load.

The package: :mod:`~commcp_runtime.config.run` (the run configuration, its loading and
overrides), :mod:`~commcp_runtime.config.sections` (the plain sections),
:mod:`~commcp_runtime.config.variants` and :mod:`~commcp_runtime.config.registry` (sections
of registered kinds: scene sources, model backends), :mod:`~commcp_runtime.config.toml`
(writing a configuration as TOML), :mod:`~commcp_runtime.config.help` (the keys' help).
"""

from commcp_runtime.config.run import (
    RETIRED_KEYS,
    AgentConfig,
    BusConfig,
    CameraConfig,
    ConformalConfig,
    FileScene,
    MeshScene,
    ModelConfig,
    ModelsConfig,
    OracleModel,
    OutputConfig,
    ProceduralScene,
    RerunConfig,
    RobotsConfig,
    RunConfig,
    SceneConfig,
    SimConfig,
    SuperviseConfig,
    TimeConfig,
    TransformersModel,
    build,
    import_plugins,
    load_config,
    read_config_file,
    to_dict,
    to_overrides,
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
