"""Open3D for ray casting, imported without the viewer and ML packages its `__init__` pulls in.

`import open3d` also imports `open3d.visualization` (plotly and dash: about half of the import's
0.9-1.9 s of CPU) and `open3d.ml`, which the simulator never uses. When open3d is not imported
yet, those two are held off by placeholder modules during the import and removed afterwards, so
that a later `import open3d.visualization` (or `open3d.ml`) still loads the real package.
"""

from __future__ import annotations

import sys
import threading
import types

_SKIPPED = ("open3d.visualization", "open3d.ml")
_lock = threading.Lock()


def open3d():
    """The open3d module (core, t.geometry.RaycastingScene, ...)."""
    module = sys.modules.get("open3d")
    if module is not None:
        return module
    with _lock:
        placeholders = {name: types.ModuleType(name) for name in _SKIPPED if name not in sys.modules}
        sys.modules.update(placeholders)
        try:
            import open3d as module
        finally:
            for name, placeholder in placeholders.items():
                if sys.modules.get(name) is placeholder:
                    del sys.modules[name]
    return module
