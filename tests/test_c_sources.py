"""Every C source optik ships compiles without a warning (-Wall -Wextra -Werror).

The per-program parts (the generated headers) are stubbed here with small, valid values, so
that what is checked is the packaged C file itself; each family's own tests compile it with
its real header and compare its answers with the Python path.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

import optik

ROOT = Path(optik.__file__).resolve().parent


def _compiler() -> str:
    cc = optik.build.compiler()
    if cc is None:
        pytest.skip("no C compiler")
    return cc


# the CasADi side of a generated library, as nlp_sqp.c sees it: types, prototypes, work sizes
_CASADI_STUB = """
#include <stddef.h>
typedef double casadi_real;
typedef long long int casadi_int;
{protos}
"""


def _proto(name: str) -> str:
    return (f"int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw, "
            f"casadi_real* w, int mem);\n"
            f"#define {name}_SZ_ARG 4\n#define {name}_SZ_RES 4\n"
            f"#define {name}_SZ_IW 1\n#define {name}_SZ_W 8\n")


def test_the_compiled_sqp_loop_compiles_without_warnings(tmp_path):
    """optik/solvers/nlp_sqp.c (with daqp_kept.c) after a stub of its generated header."""
    from optik.solvers.differential.cstep import _include_flag
    from optik.solvers.nlp_sqp import _header, sqp_c

    class _F:  # what _header reads of a casadi.Function
        def __init__(self, name: str) -> None:
            self._name = name

        def name(self) -> str:
            return self._name

    fs = [_F("stub_fg"), _F("stub_jac"), _F("stub_hess")]
    head = _header("t_prog", *fs, nx=5, ng=2, npar=3, blocks=([0, 3, 5], [0, 1, 2, 3, 4]))
    protos = "".join(_proto(f.name()) for f in fs)
    unit = tmp_path / "sqp_unit.c"
    unit.write_text(_CASADI_STUB.format(protos=protos) + head + "\n" + sqp_c())
    proc = subprocess.run([_compiler(), "-O2", "-fPIC", "-ffp-contract=off", "-Wall", "-Wextra",
                           "-Werror", _include_flag(), "-c", str(unit), "-o",
                           str(tmp_path / "sqp.o")], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert proc.stderr == ""



def test_every_shipped_c_file_is_checked_by_a_warning_test():
    """A new .c file in the package needs a -Wall -Wextra -Werror test somewhere."""
    tests = Path(__file__).resolve().parent
    texts = [p.read_text(encoding="utf-8") for p in sorted(tests.glob("test_*.py"))]
    checking = [t for t in texts if '"-Wextra"' in t and '"-Werror"' in t]
    shipped = sorted(p for p in ROOT.rglob("*.c") if "_vendor" not in p.parts)
    assert shipped and checking
    unchecked = [p.relative_to(ROOT).as_posix() for p in shipped
                 if not any(p.name in t for t in checking)]
    assert not unchecked, unchecked
