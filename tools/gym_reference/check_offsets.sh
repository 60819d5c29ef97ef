#!/bin/sh
# Prints offsetof() of the mjModel/mjData fields the `mujoco` shim reads, from the installed
# MuJoCo headers, beside the shim's constants; exits non-zero on a mismatch.
set -eu
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
cat > "$dir/off.c" <<'C'
#include <stdio.h>
#include <stddef.h>
#include <mujoco/mujoco.h>
#define M(f) printf("model %s %zu\n", #f, offsetof(mjModel, f));
#define D(f) printf("data %s %zu\n", #f, offsetof(mjData, f));
int main(void) {
  M(nq) M(nv) M(nu) M(na) M(nbody) M(opt) M(actuator_ctrlrange) M(qpos0)
  D(qpos) D(qvel) D(act) D(ctrl) D(xpos) D(cfrc_ext)
  printf("option timestep %zu\n", offsetof(mjOption, timestep));
  return 0;
}
C
cc "$dir/off.c" -o "$dir/off"
"$dir/off" > "$dir/headers.txt"
here=$(dirname "$0")
python3 - "$dir/headers.txt" "$here/mujoco/__init__.py" <<'PY'
import ast, sys
headers = [line.split() for line in open(sys.argv[1])]
tree = ast.parse(open(sys.argv[2]).read())
const = {}
for node in tree.body:
    if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
        try:
            const[node.targets[0].id] = ast.literal_eval(node.value)
        except ValueError:
            pass
shim = {("model", k): v for k, v in const["_MODEL_INT"].items()}
shim.update({("model", k): v for k, v in const["_MODEL_PTR"].items()})
shim[("model", "opt")] = const["_MODEL_OPT"]
shim.update({("data", k): v for k, v in const["_DATA_PTR"].items()})
shim[("option", "timestep")] = 0
bad = 0
for kind, field, offset in headers:
    ok = shim[(kind, field)] == int(offset)
    bad += not ok
    print(f"{kind:6} {field:20} header {offset:>6} shim {shim[(kind, field)]:>6} {'ok' if ok else 'MISMATCH'}")
sys.exit(1 if bad else 0)
PY
