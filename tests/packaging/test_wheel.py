"""The built wheel, installed into a fresh virtual environment, holds every module once, under the
cogad namespace only: the design card's top-level folders install as cogad.perception,
cogad.intent_planner, cogad.trajectory_planner, cogad.safety and cogad.benchmarks."""
import subprocess
import sys
import textwrap
from pathlib import Path

from cogad import SHIPPED_CHECKPOINTS

REPO = Path(__file__).resolve().parents[2]
# import names that other distributions own (`safety` is a vulnerability scanner on PyPI)
FOREIGN_NAMES = ("safety", "perception", "intent_planner", "trajectory_planner", "benchmarks")

CHECK = textwrap.dedent(f"""
    import importlib, importlib.util, pkgutil, sys
    from pathlib import Path
    import cogad
    root = Path(cogad.__file__).resolve().parent
    assert root.parent == Path(sys.argv[1]).resolve(), f"cogad imported from {{root}}, not the wheel"
    names = [m.name for m in pkgutil.walk_packages(cogad.__path__, "cogad.") if not m.name.endswith("__main__")]
    for name in names:
        module = importlib.import_module(name)
        assert Path(module.__file__).resolve().is_relative_to(root), (name, module.__file__)
    for foreign in {FOREIGN_NAMES!r}:
        assert importlib.util.find_spec(foreign) is None, f"{{foreign}} importable outside cogad"
    files = {{}}
    for name, module in list(sys.modules.items()):
        path = getattr(module, "__file__", None)
        if path and Path(path).resolve().is_relative_to(root):
            assert path not in files, f"{{path}} imported as {{files[path]}} and {{name}}"
            files[path] = name
    for name in {SHIPPED_CHECKPOINTS!r}:
        assert (root / "checkpoints" / name / "model.safetensors").is_file(), f"shipped checkpoint {{name}} missing"
    print(len(names))
""")


def test_wheel_installs_every_module_once_under_cogad(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels),
                    str(REPO)], check=True, cwd=tmp_path)
    wheel = next(wheels.glob("cogad-*.whl"))
    venv = tmp_path / "venv"
    # the environment's packages stay visible for the dependencies (torch and the rest); the wheel's
    # cogad, in the venv's own site-packages, comes first
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target", site,
                    str(wheel)], check=True, cwd=tmp_path)
    out = subprocess.run([str(python), "-c", CHECK, site], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert int(out.stdout.split()[-1]) > 60  # every module of the house was imported
