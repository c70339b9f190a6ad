"""The generated gRPC modules of the lab API (built from idl/, never committed)."""
import os
import sys


def load_stubs():
    """Imports the generated modules (lab_pb2, lab_pb2_grpc, health_pb2, health_pb2_grpc)."""
    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [os.environ.get("NANOMRAC_PYTHON_STUBS", ""),
                  os.path.join(here, "..", "..", "..", "build", "python")]
    for c in candidates:
        if c and os.path.isdir(os.path.join(c, "nanomrac", "lab", "v1")) and c not in sys.path:
            sys.path.insert(0, c)
            break
    try:
        from nanomrac.lab.v1 import lab_pb2, lab_pb2_grpc  # noqa: E402
        from nanomrac_std.health.v1 import health_pb2, health_pb2_grpc  # noqa: E402
    except ImportError as e:  # pragma: no cover - a clear message instead of a traceback
        raise ImportError("nanomrac_lab: the generated stubs are missing (build the project, or set "
                          "NANOMRAC_PYTHON_STUBS to the build's python directory): %s" % e)
    return lab_pb2, lab_pb2_grpc, health_pb2, health_pb2_grpc



pb, pb_grpc, health_pb2, health_pb2_grpc = load_stubs()
