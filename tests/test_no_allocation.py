"""The per-frame kernels allocate nothing: their compiled code (numba's LLVM IR) calls no allocator.

Every compiled function of the frame's modules that a frame of a world using every stage
(update rates with held rows that move, pose sharing, every built-in effect, a prop attached to
a joint, planted feet over a height field, agents with a goal and an obstacle) compiled is
compiled again here without the on-disk cache (code loaded from the cache cannot be inspected)
and its IR searched for calls to numba's allocators. Arrays made in a kernel's loop would show
as such calls; the stages' Python sides allocate what the kernels need.
"""

import re
import warnings

import numpy as np
from numba import njit
from numba.core.dispatcher import Dispatcher

import oslecs.attachments
import oslecs.culling
import oslecs.effects_library
import oslecs.ground
import oslecs.ik
import systems.avoidance
import systems.blending
import systems.clock
import systems.dq_skinning
import systems.effects
import systems.feet
import systems.gait
import systems.local_to_model
import systems.morph
import systems.pose_sharing
import systems.sampling
import systems.skinning
import systems.steering
import systems.update_rate
from oslecs import World
from oslecs.agents import Circle, Point
from oslecs.effects_library import BUILTIN_EFFECTS
from oslecs.ground import HeightField
from oslecs.model import with_skinning
from tests.synth import random_model

MODULES = (systems.update_rate, systems.clock, systems.pose_sharing, systems.sampling, systems.blending,
           systems.local_to_model, systems.skinning, oslecs.attachments, oslecs.effects_library, oslecs.ik,
           systems.feet, oslecs.ground, systems.steering, systems.avoidance, systems.gait, oslecs.culling,
           systems.dq_skinning, systems.morph)
ALLOCATOR = re.compile(r"call [^\n]*@\"?(NRT_MemInfo_alloc\w*|NRT_MemInfo_new\w*|NRT_Allocate\w*)")


def _run_every_stage():
    person, prop = random_model(3, joints=9, vertices=53), random_model(4, joints=2, vertices=8)
    world = World(layers=2)
    ids = world.spawn(person, 2 * 16 + 3, clip="c0")  # two blocks and single characters in skinning
    world.set_update_rate(ids, np.where(np.arange(len(ids)) % 3 == 0, 2, 1))  # held rows, moved below
    world.set_pose_sharing(ids[:12], 0.5)
    sk = person.skeleton
    chain = next([int(sk.parents[sk.parents[j]]), int(sk.parents[j]), j] for j in range(sk.num_joints)
                 if sk.parents[j] >= 0 and sk.parents[sk.parents[j]] >= 0)
    for joint, kind in enumerate(BUILTIN_EFFECTS, start=2):  # every built-in effect, pre, post and chain
        joints = chain if kind in ("two_bone_ik", "aim_chain") else [f"j{joint}"]
        world.add_effect(ids, kind, joints, **({"target": (0.1, 0.2, 0.3)} if kind == "two_bone_ik" else {}))
    world.attach(world.spawn(prop, 3), ids[:3], "j5")
    world.spawn(with_skinning(random_model(5, joints=4, vertices=20), "dual_quaternion"), 3, clip="c0")
    from tests.test_morph import _morph_model

    for method in ("linear", "dual_quaternion"):  # morph targets: the weights stage and the skin stage's pass
        morphing = with_skinning(_morph_model(6), method)
        world.set_morph_weights(world.spawn(morphing, 3, clip="c0"), {"m1": 0.5})
    world.set_ground(HeightField([[0.0, 0.3], [0.2, 0.5]], origin=(-1.0, -1.0), spacing=2.0))
    world.plant_feet(ids, legs=[[sk.names[j] for j in chain]])
    world.set_obstacles([Circle((5.0, 5.0), 0.5)])
    world.add_agents(ids[:8], radius=0.05)
    world.set_goals(ids[:8], Point((3.0, 3.0)))
    placement = world.table(person).columns["placement"]
    serial_max = systems.clock.SERIAL_MAX
    try:
        for k in range(4):
            placement[: len(ids), 0, 3] += 0.1
            systems.clock.SERIAL_MAX = serial_max if k % 2 else 0  # the clocks' parallel kernel runs too
            world.step(1 / 30)
        oslecs.culling.spheres(world, person)  # the culling's bounds (a run's, between steps)
    finally:
        systems.clock.SERIAL_MAX = serial_max
    return world


def _kernels():
    """(name, dispatcher) of every function of MODULES and every effect kernel compiled so far."""
    found = {}
    for module in MODULES:
        for name, obj in vars(module).items():
            if isinstance(obj, Dispatcher) and obj.signatures and obj.py_func.__module__ == module.__name__:
                found[f"{module.__name__}.{name}"] = obj
    for kernels in systems.effects._BY_FUNCTION.values():  # (pre, post, chain)
        for kernel in kernels:
            if kernel.signatures:
                found[f"systems.effects.{kernel.py_func.__name__}({id(kernel):x})"] = kernel
    return found


def _ir(dispatcher, signature) -> str:
    """LLVM IR of ``dispatcher`` for ``signature`` and of what it links (its parallel loops' bodies)."""
    library = dispatcher.overloads[signature].library
    if getattr(library, "_disable_inspection", False):  # loaded from numba's cache: compile it here
        options = {k: v for k, v in dispatcher.targetoptions.items() if k not in ("cache", "nopython")}
        library = njit(signature, **options)(dispatcher.py_func).overloads[signature].library
    texts, todo, seen = [], [library], set()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a linked function loaded from the cache: it is checked on its own
        while todo:
            library = todo.pop()
            if id(library) in seen:
                continue
            seen.add(id(library))
            texts.append(library.get_llvm_str())
            todo.extend(getattr(library, "_linking_libraries", ()))
    return "\n".join(texts)


def test_the_frames_kernels_call_no_allocator():
    _run_every_stage()
    allocating, checked = {}, set()
    while True:  # compiling a kernel afresh compiles the functions it calls (their signatures appear)
        kernels = _kernels()
        todo = {(name, sig) for name, d in kernels.items() for sig in d.signatures} - checked
        if not todo:
            break
        for name, signature in sorted(todo, key=str):
            checked.add((name, signature))
            dispatcher = kernels[name]
            ir = _ir(dispatcher, signature)
            # the code itself was read, not a stub (numba returns one for code loaded from its cache)
            assert re.search(rf"define [^\n]*{dispatcher.py_func.__name__}", ir), name
            if dispatcher.targetoptions.get("parallel"):
                assert "__numba_parfor_gufunc" in ir, name  # and its parallel loop's body
            calls = ALLOCATOR.findall(ir)
            if calls:
                allocating[name] = sorted(set(calls))
    names = {name for name, _ in checked}
    expected = {"systems.sampling._sample", "systems.blending._blend", "systems.clock._advance",
                "systems.clock._advance_serial", "systems.local_to_model._fk", "systems.skinning._skin",
                "systems.skinning._skin_single", "systems.dq_skinning.skin_dq", "systems.morph._weights",
                "systems.morph._morph",
                "systems.update_rate._schedule", "systems.update_rate._move_held", "systems.pose_sharing._group",
                "systems.pose_sharing._copy", "oslecs.attachments._place", "systems.feet._plant",
                "systems.feet._plant_one", "systems.feet._overstretched", "oslecs.ground.height_at",
                "systems.steering.steer", "systems.steering.move", "systems.avoidance._bin", "systems.avoidance._orca",
                "systems.avoidance._agent", "systems.avoidance._gather", "systems.gait.drive",
                "oslecs.culling._spheres"}
    expected |= {f"oslecs.effects_library.{kind.function.py_func.__name__}" for kind in BUILTIN_EFFECTS.values()}
    assert expected <= names, expected - names
    assert sum(name.startswith("systems.effects.") for name in names) >= 3  # apply_pre, apply_post, apply_chain
    assert not allocating
