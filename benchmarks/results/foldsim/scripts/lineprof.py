"""Poor man's line timer: top-level statements of chosen functions timed (thread time),
VP half OC map kept, odometry-only steps after step 300; per line: mean us per call."""
import ast, inspect, sys, time, textwrap, importlib, collections
import numpy as np
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

ACC = collections.defaultdict(float)
CNT = collections.defaultdict(int)
ON = [False]
clock = time.perf_counter

def instrument(modname, qual):
    mod = importlib.import_module(modname)
    owner = mod
    parts = qual.split(".")
    for p in parts[:-1]:
        owner = getattr(owner, p)
    fn = owner.__dict__[parts[-1]] if isinstance(owner, type) else getattr(mod, parts[-1])
    src = textwrap.dedent(inspect.getsource(fn))
    first = fn.__code__.co_firstlineno
    tree = ast.parse(src)
    fdef = tree.body[0]
    fdef.decorator_list = []
    tag = qual
    def marked(body, depth):
        out = []
        for stmt in body:
            line = stmt.lineno + first - 1
            if isinstance(stmt, ast.If) and depth < 2:
                stmt.body = marked(stmt.body, depth + 1)
                if stmt.orelse:
                    stmt.orelse = marked(stmt.orelse, depth + 1)
                out.append(stmt)
                continue
            out.append(stmt)
            if isinstance(stmt, ast.Return):
                continue
            out.append(ast.parse(f"__t0 = __mark({tag!r}, {line}, __t0)").body[0])
        return out
    new = [ast.parse("__t0 = __clock()").body[0]] + marked(fdef.body, 0)
    # returns: wrap value
    class R(ast.NodeTransformer):
        def visit_FunctionDef(self, node):
            return node if node is fdef else node
        def visit_Return(self, node):
            line = node.lineno + first - 1
            v = node.value or ast.Constant(None)
            call = ast.Call(ast.Name("__ret", ast.Load()), [ast.Constant(tag), ast.Constant(line), ast.Name("__t0", ast.Load()), v], [])
            return ast.copy_location(ast.Return(call), node)
    fdef.body = new
    R().visit(fdef)
    ast.fix_missing_locations(tree)
    g = mod.__dict__
    g["__clock"] = clock
    def mark(tag, line, t0):
        t = clock()
        if ON[0]:
            ACC[(tag, line)] += t - t0; CNT[(tag, line)] += 1
        return clock()
    def ret(tag, line, t0, v):
        if ON[0]:
            ACC[(tag, line)] += clock() - t0; CNT[(tag, line)] += 1
        return v
    g["__mark"], g["__ret"] = mark, ret
    code = compile(tree, inspect.getsourcefile(fn), "exec")
    ns = {}
    exec(code, g, ns)
    newfn = ns[parts[-1]]
    if isinstance(owner, type):
        setattr(owner, parts[-1], newfn)
    else:
        setattr(mod, parts[-1], newfn)
    return newfn

targets = [a.split(":") for a in sys.argv[1:]]
for modname, qual in targets:
    instrument(modname, qual)
# re-bind imported names in callers
import swf_gtsam.window.marginalization as M, swf_gtsam.window.map_conditional as MC, swf_gtsam.window.smoother as S
for mod in (M, MC, S):
    for modname, qual in targets:
        name = qual.split(".")[-1]
        src = importlib.import_module(modname)
        if "." not in qual and hasattr(mod, name) and mod is not src:
            setattr(mod, name, getattr(src, name))
import os
DATA = os.environ.get("DATA", "sim")
stream = load(DATA, 400 if DATA == "sim" else None)
config = WindowConfig() if DATA == "sim" else WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
odo = odometry_only(inputs)
sel = (lambda k: k > 50) if DATA == "sim" else (lambda k: bool(odo[k]) and k > 300)
for rep in range(3):
    sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
    for k, (a, kw) in enumerate(inputs):
        ON[0] = rep >= 1 and sel(k)
        sm.update(*a, **kw)
        ON[0] = False
        if k < len(asked):
            sm.marginal_covariances(asked[k])
n = 2 * sum(1 for k in range(len(inputs)) if sel(k))
for (tag, line), t in sorted(ACC.items()):
    print(f"{tag:30s} {line:5d} {1e6 * t / n:8.2f} us/step  {CNT[(tag, line)] / n:.2f}")
