"""A ctypes stand-in for the `mujoco` Python package over Debian's libmujoco.so (2.2.2).

It exposes only what gymnasium's `MujocoEnv` and its Swimmer-v5 / Ant-v5 environments call,
so that gymnasium's own environment classes step MuJoCo 2.2.2 unchanged:
`MjModel.from_xml_path`, `MjData`, `mj_step` (with `nstep`), `mj_forward`, `mj_resetData`,
`mj_rnePostConstraint`, `mj_name2id`, the model sizes, `opt.timestep`,
`actuator_ctrlrange`, and the data arrays `qpos`, `qvel`, `act`, `ctrl`, `xpos`, `cfrc_ext`
as numpy views of MuJoCo's own memory, and `data.body(name_or_id).xpos`.

Rendering is not provided: `model.vis.global_` is a plain Python object holding the two
offscreen sizes gymnasium writes (they have no effect on physics), and `mjtObj` has only the
members gymnasium's renderer construction looks up. The struct offsets below were read with
`offsetof` from /usr/include/mujoco/mjmodel.h and mjdata.h (`check_offsets.sh` re-checks them).
"""

import ctypes
import os
import types

import numpy as np

__version__ = "2.2.2"

_LIB = ctypes.CDLL(os.environ.get("GRAPHOP_LIBMUJOCO", "libmujoco.so.2.2.2"))

_LIB.mj_version.restype = ctypes.c_int
if _LIB.mj_version() != 222:
    raise ImportError(f"libmujoco reports version {_LIB.mj_version()}, this shim is for 222")

_LIB.mj_loadXML.restype = ctypes.c_void_p
_LIB.mj_loadXML.argtypes = [ctypes.c_char_p, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int]
_LIB.mj_makeData.restype = ctypes.c_void_p
_LIB.mj_makeData.argtypes = [ctypes.c_void_p]
for _name in ("mj_step", "mj_forward", "mj_resetData", "mj_rnePostConstraint"):
    getattr(_LIB, _name).restype = None
    getattr(_LIB, _name).argtypes = [ctypes.c_void_p, ctypes.c_void_p]
_LIB.mj_name2id.restype = ctypes.c_int
_LIB.mj_name2id.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p]
_LIB.mj_deleteModel.argtypes = [ctypes.c_void_p]
_LIB.mj_deleteData.argtypes = [ctypes.c_void_p]

# offsetof(mjModel, ·) and offsetof(mjData, ·) in MuJoCo 2.2.2 (x86_64).
_MODEL_INT = {"nq": 0, "nv": 4, "nu": 8, "na": 12, "nbody": 16}
_MODEL_OPT = 232  # mjOption; timestep is its first field
_MODEL_PTR = {"actuator_ctrlrange": 2792, "qpos0": 1096}
_DATA_PTR = {
    "qpos": 40376,
    "qvel": 40384,
    "act": 40392,
    "ctrl": 40408,
    "xpos": 40480,
    "cfrc_ext": 41168,
}


def _int_at(address):
    return ctypes.c_int.from_address(address).value


def _array(base, offset, shape):
    """A numpy float64 view of the mjtNum array whose pointer sits at `base + offset`."""
    pointer = ctypes.c_void_p.from_address(base + offset).value
    count = int(np.prod(shape))
    if count == 0:
        return np.zeros(shape)
    buffer = (ctypes.c_double * count).from_address(pointer)
    return np.ctypeslib.as_array(buffer).reshape(shape)


class mjtObj:
    """The object types gymnasium looks up by name (values of mjmodel.h's `mjtObj`)."""

    mjOBJ_BODY = 1
    mjOBJ_CAMERA = 7


class _Option:
    def __init__(self, model):
        self._model = model

    @property
    def timestep(self):
        return ctypes.c_double.from_address(self._model._ptr + _MODEL_OPT).value


class MjModel:
    """A compiled model (`mjModel*` owned by this object)."""

    def __init__(self, pointer):
        self._ptr = pointer
        self.opt = _Option(self)
        self.vis = types.SimpleNamespace(
            global_=types.SimpleNamespace(offwidth=640, offheight=480)
        )

    @staticmethod
    def from_xml_path(path):
        error = ctypes.create_string_buffer(1000)
        pointer = _LIB.mj_loadXML(os.fsencode(path), None, error, len(error))
        if not pointer:
            raise ValueError(error.value.decode())
        return MjModel(pointer)

    def __getattr__(self, name):
        if name in _MODEL_INT:
            return _int_at(self._ptr + _MODEL_INT[name])
        if name == "actuator_ctrlrange":
            return _array(self._ptr, _MODEL_PTR[name], (self.nu, 2))
        if name == "qpos0":
            return _array(self._ptr, _MODEL_PTR[name], (self.nq,))
        raise AttributeError(name)

    def __del__(self):
        if getattr(self, "_ptr", None):
            _LIB.mj_deleteModel(self._ptr)


class _Body:
    def __init__(self, data, index):
        self.xpos = data.xpos[index]


class MjData:
    """Simulation data (`mjData*` owned by this object) with numpy views of its arrays."""

    def __init__(self, model):
        self._model = model
        self._ptr = _LIB.mj_makeData(model._ptr)
        if not self._ptr:
            raise MemoryError("mj_makeData failed")

    def __getattr__(self, name):
        m = self.__dict__["_model"]
        shapes = {
            "qpos": (m.nq,),
            "qvel": (m.nv,),
            "act": (m.na,),
            "ctrl": (m.nu,),
            "xpos": (m.nbody, 3),
            "cfrc_ext": (m.nbody, 6),
        }
        if name in shapes:
            return _array(self.__dict__["_ptr"], _DATA_PTR[name], shapes[name])
        raise AttributeError(name)

    def body(self, key):
        """The body named `key` (or with index `key`), with its `xpos` row."""
        if isinstance(key, str):
            index = mj_name2id(self._model, mjtObj.mjOBJ_BODY, key)
            if index < 0:
                raise KeyError(key)
        else:
            index = int(key)
        return _Body(self, index)

    def __del__(self):
        if getattr(self, "_ptr", None):
            _LIB.mj_deleteData(self._ptr)


def mj_step(model, data, nstep=1):
    """`nstep` calls of MuJoCo's `mj_step` (2.2.2 has no `nstep` argument)."""
    for _ in range(nstep):
        _LIB.mj_step(model._ptr, data._ptr)


def mj_forward(model, data):
    _LIB.mj_forward(model._ptr, data._ptr)


def mj_resetData(model, data):
    _LIB.mj_resetData(model._ptr, data._ptr)


def mj_rnePostConstraint(model, data):
    _LIB.mj_rnePostConstraint(model._ptr, data._ptr)


def mj_name2id(model, kind, name):
    return _LIB.mj_name2id(model._ptr, int(kind), name.encode())
