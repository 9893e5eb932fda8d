#!/usr/bin/python3
"""Checks an ONNX file with Debian's python3-onnx (run it with /usr/bin/python3).

    /usr/bin/python3 tools/onnx_check.py model.onnx

onnx.checker.check_model with full_check (the operator schemas and shape inference),
then: the opset and IR version are what we write, and protobuf's own serialisation of the
parsed model is byte for byte the file (our writer, src/nn/onnx.cpp, writes what
protobuf writes). Prints one line and exits 0 when all hold, 1 otherwise; 77 when the
onnx module is missing (apt-get install python3-onnx).
"""
import sys

try:
    import onnx
    from onnx import shape_inference
except ImportError:
    print("SKIPPED: the onnx Python module is missing (apt-get install python3-onnx)")
    sys.exit(77)


def main(path):
    data = open(path, "rb").read()
    m = onnx.load_from_string(data)
    onnx.checker.check_model(m, full_check=True)
    opsets = {o.domain: o.version for o in m.opset_import}
    if opsets != {"": 17} or m.ir_version != 8:
        print(f"{path}: opset {opsets}, IR {m.ir_version}; expected ai.onnx 17, IR 8")
        return 1
    if m.SerializeToString() != data:
        print(f"{path}: protobuf re-serialises the parsed model differently from the file")
        return 1
    inferred = shape_inference.infer_shapes(m, check_type=True, strict_mode=True)
    outs = {o.name: [d.dim_value or d.dim_param for d in o.type.tensor_type.shape.dim] for o in inferred.graph.output}
    print(f"{path}: onnx {onnx.__version__} checker ok (full check), opset 17, IR 8, "
          f"{len(m.graph.node)} nodes, canonical bytes; outputs {outs}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
