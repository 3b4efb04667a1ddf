"""`Model`: the derived plant (1)-(5) as numeric CasADi functions.

Loading needs CasADi only: the functions are built from the module that
`wmr-codegen generate` wrote, read as data and never run (model_reader.py),
never by SymPy at run time.
"""
from __future__ import annotations

from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.fsutil import read_generate_manifest, verified_file
from wmr_codegen.model_reader import read_model
from wmr_codegen.tomlio import utf8_text

ArrayLike = Sequence[float] | np.ndarray
MODULE = "model_functions.py"


def packaged_generated_dir() -> Path:
    """The Table 1 artifacts installed with the package.

    In a source checkout that was not installed, `wmr_codegen.generated` does
    not exist (it is generated/ mapped by pyproject.toml); use generated/.
    """
    try:
        return Path(str(resources.files("wmr_codegen.generated")))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[1] / "generated"


def _vec(x: ArrayLike | None, n: int, name: str) -> np.ndarray:
    arr = np.zeros(n) if x is None else np.asarray(x, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} entries, got shape {np.shape(x)}")
    return arr


class Model:
    """The WMR plant for one parameter set.

    Convention of (5): M v' + B(v) v + tau_slip(v, slip, slip_rate) = tau, with
    v = [phi_R', phi_L'], slip = [gamma_R', gamma_L', eta'] and x = [x_M, y_M,
    theta, phi_R', phi_L'].
    """

    def __init__(self, functions: dict[str, ca.Function], params: dict[str, float], source: Path, text: str | None = None,
                 unmodeled: dict[str, float] | None = None, ratings: dict[str, float] | None = None):
        self.functions = functions
        self.params = dict(params)
        self.source = source
        self.text = text  # the model_functions.py the functions were built from, as checked
        # The robot table's optional plant keys (wmr_codegen.unmodeled), as `generate` recorded them.
        self.unmodeled = dict(unmodeled or {})
        # The robot table's ratings (wmr_codegen.ratings: top speed, torque limit), as `generate` recorded them.
        self.rated = dict(ratings or {})

    @property
    def ratings(self):
        """The robot's Ratings (wmr_codegen.ratings), with an old table's motor_top_speed."""
        from wmr_codegen.ratings import ratings_of

        return ratings_of(self.rated, self.unmodeled)

    @classmethod
    def load(cls, path: str | Path | None = None) -> "Model":
        """Load a directory written by `wmr-codegen generate`; None means packaged Table 1.

        Nothing in the directory is run: every file its manifest lists must have
        the SHA-256 listed, and model_functions.py is read as data
        (wmr_codegen.model_reader). Anything else is an InputError naming the file.
        """
        directory = packaged_generated_dir() if path is None else Path(path)
        module_file = directory / MODULE
        if not module_file.is_file():
            raise InputError(str(directory), None, "no model_functions.py: not a directory written by 'wmr-codegen generate'")
        manifest = read_generate_manifest(directory)
        raw = verified_file(directory, manifest, MODULE)
        model = cls.from_source(utf8_text(raw, module_file, bom=False), directory)
        if manifest.get("params") != model.params:
            raise InputError(str(directory), None, "manifest and model_functions.py disagree on the parameters; regenerate")
        if "unmodeled" in manifest:
            from wmr_codegen.tomlio import table
            from wmr_codegen.unmodeled import KEYS, validate_unmodeled

            recorded = table(manifest["unmodeled"], str(directory / "manifest.json"), "unmodeled", KEYS)
            model.unmodeled = validate_unmodeled(recorded, str(directory / "manifest.json"))
            model._check_payload(str(directory / "manifest.json"))
        if "ratings" in manifest:
            from wmr_codegen.ratings import KEYS as RATINGS, validate_ratings
            from wmr_codegen.tomlio import check_keys, table

            recorded = table(manifest["ratings"], str(directory / "manifest.json"), "ratings", RATINGS)
            check_keys(recorded, RATINGS, str(directory / "manifest.json"), prefix="ratings.")
            model.rated = validate_ratings(recorded, str(directory / "manifest.json"), prefix="ratings.")
        return model

    def _check_payload(self, file: str) -> None:
        """M + dM with the recorded payload, the matrix the plant integrates, must be usable in double
        (params.loaded_inertia_problem; generate checked M alone, and the manifest is not hashed)."""
        from wmr_codegen.params import loaded_inertia_problem

        if "payload_M" not in self.functions:  # written before the payload existed: the loop refuses it by name
            return
        found = loaded_inertia_problem(self.params, self.unmodeled, lambda p: self.M(),
                                       lambda p, pay: self._call("payload_M", pay))
        if found is not None:
            key, problem = found
            raise InputError(file, f"unmodeled.{key}", f"out of range (got {self.unmodeled[key]!r}): {problem}; "
                             "regenerate the directory with a payload that keeps it usable")

    @classmethod
    def from_source(cls, source: str, origin: Path) -> "Model":
        """Build from the text of a generated model_functions.py (see derive/emit.py), without running it."""
        program = read_model(source, str(Path(origin) / MODULE))
        return cls(program.build(), program.params, origin, text=source)

    def _call(self, name: str, *args: Any) -> np.ndarray:
        out = self.functions[name].call([ca.DM(a) for a in args])[0]
        return np.array(out, dtype=float).squeeze(axis=-1) if out.shape[1] == 1 else np.array(out, dtype=float)

    def M(self) -> np.ndarray:
        """Inertia matrix of (5), 2x2."""
        return self._call("M")

    def B(self, v: ArrayLike) -> np.ndarray:
        """Centrifugal and Coriolis matrix B(v) of (5), 2x2."""
        return self._call("B", _vec(v, 2, "v"))

    def tau_slip(self, v: ArrayLike, slip: ArrayLike, slip_rate: ArrayLike) -> np.ndarray:
        """Slip-induced torque of (5), 2-vector."""
        return self._call("tau_slip", _vec(v, 2, "v"), _vec(slip, 3, "slip"), _vec(slip_rate, 3, "slip_rate"))

    def xdot(
        self,
        x: ArrayLike,
        tau: ArrayLike,
        slip: ArrayLike,
        slip_rate: ArrayLike,
        tau_dist: ArrayLike | None = None,
    ) -> np.ndarray:
        """Plant right-hand side: (3) with (1)-(2) for the pose, (5) for v'.

        tau_dist is an extra disturbance torque, kept apart from tau_slip.
        """
        return self._call(
            "xdot", _vec(x, 5, "x"), _vec(tau, 2, "tau"), _vec(slip, 3, "slip"),
            _vec(slip_rate, 3, "slip_rate"), _vec(tau_dist, 2, "tau_dist"),
        )

    def h(self, zeta: ArrayLike) -> np.ndarray:
        """h(zeta) of (12), 2x2."""
        return self._call("h", _vec(zeta, 2, "zeta"))

    def det_h(self, zeta: ArrayLike) -> float:
        """det h(zeta) = -zeta_1 r^2 / (2b) (Remark 2 with the sign corrected)."""
        return float(np.asarray(self._call("det_h", _vec(zeta, 2, "zeta"))).item())

    def chi(self, zeta: ArrayLike, slip: ArrayLike) -> np.ndarray:
        """chi(zeta, slip) of (12), 2-vector."""
        return self._call("chi", _vec(zeta, 2, "zeta"), _vec(slip, 3, "slip"))
