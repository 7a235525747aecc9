"""Small hand-written C FMUs for tests: compile one C source against fmpy's FMI headers and
package it with its model description (tests/test_fmu_kinds.py, tests/test_fmi_edges.py)."""
from __future__ import annotations

import re
import subprocess
import zipfile
from pathlib import Path

import fmpy

FMPY_C = Path(fmpy.__file__).resolve().parent / "c-code"


def _stubs(header: str, source: str) -> str:
    """Definitions returning an error for every FMI function of `header` that `source` does not
    define: fmpy loads every function of the standard, used or not."""
    text = re.sub(r"/\*.*?\*/", "", (FMPY_C / header).read_text(), flags=re.S)
    defined = set(re.findall(r"^[A-Za-z_][\w \*]*?\b(fmi[23][A-Z]\w*)\s*\(", source, flags=re.M))
    out = []
    for ret, name, params in re.findall(r"typedef\s+([\w \*]+?)\s*\b(fmi[23]\w+)TYPE\s*\(([^;]*?)\)\s*;", text):
        if name in defined:
            continue
        ret = " ".join(ret.split())
        params = params.replace("fmi2Byte[]", "fmi2Byte serializedState[]")
        body = "return 0;" if ret != "void" else ""
        if ret.endswith("Status"):
            body = f"return {ret[:4]}Error;"
        out.append(f"{ret} {name}({params}) {{ {body} }}")
    return "\n".join(out)


def build_c_fmu(out_dir: Path, identifier: str, source: str, model_description: str, fmi: int) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    header = "fmi2FunctionTypes.h" if fmi == 2 else "fmi3FunctionTypes.h"
    c_file = out_dir / f"{identifier}.c"
    c_file.write_text(source + "\n/* generated stubs */\n" + _stubs(header, source) + "\n")
    so = out_dir / f"{identifier}.so"
    proc = subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-std=gnu11", f"-I{FMPY_C}", str(c_file),
                           "-o", str(so), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    platform = fmpy.platform if fmi == 2 else fmpy.platform_tuple
    fmu = out_dir / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", model_description)
        zf.write(so, f"binaries/{platform}/{identifier}.so")
    return fmu
