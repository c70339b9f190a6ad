"""nanomrac_lab: a Python client of mrac-gateway (the nanomrac.lab.v1 gRPC API).

    from nanomrac_lab import Lab
    lab = Lab()                        # NANOMRAC_SERVER, NANOMRAC_TOKEN_FILE, NANOMRAC_CA
    print(lab.status().state)
    with lab.lease():                  # the operator lease, renewed while the block runs
        run = lab.start_run("payload-step", duration_s=4)
        est = lab.estimates(run)       # numpy arrays, streamed until the run ends
        done = lab.wait(run)
    print(done.summary.rmse_um, est["b0"][-1])
    rec = lab.recordings()[0]          # mrac-recorder's files (the gateway's --recordings)
    lab.download_recording(rec, rec.file_name)

Debian's python3-grpcio, python3-protobuf and python3-numpy; the message classes are
generated at build time (build/python, or $NANOMRAC_PYTHON_STUBS). docs/gateway.md. Every
call of Lab has an example in its docstring; the examples run as a test against a stack
(Gateway.Docs), in the order of the source.
"""
from .client import (Applied, Design, Estimate, EstimateRow, GainPoint, Identification, Lab, LabError, Mode, Peak,
                     Plant, Robustness, SampleChunk, Validation, load_stubs)

__all__ = ["Applied", "Design", "Estimate", "EstimateRow", "GainPoint", "Identification", "Lab", "LabError", "Mode",
           "Peak", "Plant", "Robustness", "SampleChunk", "Validation", "load_stubs"]
