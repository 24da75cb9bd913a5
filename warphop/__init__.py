"""warphop: differentiable simulation of a spring-legged hopping quadcopter on NVIDIA Warp."""

from warphop._warp_setup import configure_warp as _configure_warp

_configure_warp()

from warphop.asset import AssetError, HopperAsset, default_asset_path, load_asset  # noqa: E402
from warphop.sim import Control, Model, SimConfig, Simulator, State  # noqa: E402

__all__ = [
    "AssetError",
    "Control",
    "HopperAsset",
    "Model",
    "SimConfig",
    "Simulator",
    "State",
    "default_asset_path",
    "load_asset",
]
__version__ = "0.1.0"
