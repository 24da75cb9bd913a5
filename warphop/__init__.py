"""warphop: differentiable simulation of a spring-legged hopping quadcopter on NVIDIA Warp.

The names below load on first use, so ``import warphop`` (and ``warphop --help``) imports neither
Warp nor torch; Warp is configured (kernel cache, log level) as soon as anything imports it.
"""

from warphop._warp_setup import configure_warp_on_import as _configure_warp_on_import

_configure_warp_on_import()

_LAZY = {
    "AssetError": "warphop.asset",
    "HopperAsset": "warphop.asset",
    "default_asset_path": "warphop.asset",
    "load_asset": "warphop.asset",
    "Control": "warphop.sim",
    "Model": "warphop.sim",
    "SimConfig": "warphop.sim",
    "Simulator": "warphop.sim",
    "State": "warphop.sim",
}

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


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'warphop' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
