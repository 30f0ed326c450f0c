"""Robot descriptions, the symbolic CasADi model, controllers and C code generation."""

from zmpguard.codegen.description import (
    DEFAULT_MOTOR_K,
    Joint,
    Link,
    RobotDescription,
    bundled_robots,
    load_description,
)
from zmpguard.codegen.model import PlanarModel, build_model

__all__ = [
    "DEFAULT_MOTOR_K",
    "Joint",
    "Link",
    "RobotDescription",
    "bundled_robots",
    "load_description",
    "PlanarModel",
    "build_model",
]
