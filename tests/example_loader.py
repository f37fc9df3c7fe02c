"""Load a script of ``examples/`` as a module, the way the example tests need it."""

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load_example(script: str) -> ModuleType:
    """``examples/<script>`` as a module named after it. ``examples/`` joins ``sys.path`` (the
    scripts import their shared ``_common`` and ``_runs``) and the module joins ``sys.modules``
    (dataclasses and pickling look their module up there)."""
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))
    name = f"{Path(script).stem}_example"
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / script)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
