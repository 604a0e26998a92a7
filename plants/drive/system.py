"""The built-in SSP systems: ``three_inertia_drive`` (the component FMUs of ``plants/drive`` packed with
``three_inertia_drive.ssd``) and ``power_grid_14_governor`` (those of ``plants/grid_governor`` with
``power_grid_14_governor.ssd``), each component built like every built-in FMU by ``plants/build.py`` and packed
with its SSD into an ``.ssp`` archive.

The archive lands in the FMU cache (:func:`dcukf.plants.build.default_cache_dir`) under a name carrying a hash
of its members, so a changed component or SSD rebuilds it and an unchanged one does not.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import zipfile
from pathlib import Path

from collections.abc import Callable, Mapping

from dcukf.plants.build import build_spec_fmu, default_cache_dir, user_cache_dir
from dcukf.plants.drive.components import COMPONENTS
from dcukf.plants.errors import PlantError
from dcukf.plants.spec import PlantSpec

SSD_FILE = Path(__file__).parent / "three_inertia_drive.ssd"
GRID_GOVERNOR_SSD = Path(__file__).parents[1] / "grid_governor" / "power_grid_14_governor.ssd"


def _grid_governor_components() -> Mapping[str, PlantSpec]:
    from dcukf.plants.grid_governor.components import components

    return components()


#: the built-in SSP systems by name: (SSD file, the component specs by FMU name)
BUILTIN_SYSTEMS: dict[str, tuple[Path, Callable[[], Mapping[str, PlantSpec]]]] = {
    "three_inertia_drive": (SSD_FILE, lambda: COMPONENTS),
    "power_grid_14_governor": (GRID_GOVERNOR_SSD, _grid_governor_components),
}
_ZIP_DATE = (2020, 1, 1, 0, 0, 0)


def build_system(name: str = "three_inertia_drive", fmi_version: int = 2, cache_dir: Path | None = None) -> Path:
    """The ``.ssp`` archive of the built-in system ``name`` (its component FMUs for FMI ``fmi_version`` built
    if not cached): ``SystemStructure.ssd`` and ``resources/<component>.fmu``."""
    if name not in BUILTIN_SYSTEMS:
        raise PlantError(f"unknown built-in SSP system '{name}'; valid: {', '.join(BUILTIN_SYSTEMS)}")
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    ssd, component_specs = BUILTIN_SYSTEMS[name]
    members = {"SystemStructure.ssd": ssd.read_bytes()}
    for comp, spec in sorted(component_specs().items()):
        members[f"resources/{comp}.fmu"] = build_spec_fmu(spec, fmi_version, cache_dir=cache).read_bytes()
    h = hashlib.sha256()
    for nm, content in sorted(members.items()):
        h.update(nm.encode() + b"\0" + str(len(content)).encode() + b"\0" + content)
    target = cache / f"{name}-fmi{fmi_version}-{h.hexdigest()[:16]}.ssp"
    if target.is_file():
        return target
    tmp = cache / f".tmp-{os.getpid()}-{secrets.token_hex(8)}.ssp"
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for nm, content in members.items():
                info = zipfile.ZipInfo(nm, date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, content)
        os.replace(tmp, target)
        if cache.resolve() != user_cache_dir().resolve():  # that one may be shared by other dcukf versions
            for old in cache.glob(f"{name}-fmi{fmi_version}-*.ssp"):  # older builds of this system
                if old != target:
                    old.unlink(missing_ok=True)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise PlantError(f"cannot write the SSP archive '{target}': {exc}") from exc
        raise
    return target
