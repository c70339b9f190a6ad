#!/usr/bin/env python3
"""The structs of idl/nanomrac.idl and their members, in order, as C preprocessor lists:
NANOMRAC_IDL_STRUCTS(X) = X(SampleBlock) X(ControllerParams) ... and, for each struct T,
NANOMRAC_IDL_FIELDS_T(F) = F(run_id) F(block_seq) ...; and its enums:
NANOMRAC_IDL_ENUMS(X) = X(NodeState) ... and, for each enum E,
NANOMRAC_IDL_ENUMERATORS_E(F) = F(STATE_UNCONFIGURED) ... — what the JSON and CSV codec
(common/dds/json.cpp) and the PubSubType table (common/dds/idl_types.hpp) expand, so that no
list of IDL members or enumerators is written by hand. Run at build time (idl/CMakeLists.txt):
    idl_fields.py IDL OUT
Reads the subset of IDL the file uses (modules, consts, enums, structs of
`type name;` / `type name[N];` members); a member it cannot read is an error naming it. The
output is rewritten only when it changes (no rebuild of its users otherwise)."""
import pathlib
import re
import sys


def strip(text):
    return re.sub(r"/\*.*?\*/", "", re.sub(r"//[^\n]*", "", text), flags=re.S)


def enums(text):
    out = []
    for m in re.finditer(r"\benum\s+(\w+)\s*\{(.*?)\}\s*;", strip(text), re.S):
        names = [" ".join(e.split()) for e in m.group(2).split(",") if e.strip()]
        for n in names:
            if not re.fullmatch(r"\w+", n):
                sys.exit("idl_fields.py: cannot read the enumerator '%s' of enum %s" % (n, m.group(1)))
        out.append((m.group(1), names))
    return out


def structs(text):
    text = strip(text)
    out = []
    for m in re.finditer(r"\bstruct\s+(\w+)\s*\{(.*?)\}\s*;", text, re.S):
        members = []
        for decl in m.group(2).split(";"):
            decl = " ".join(decl.split())
            if not decl:
                continue
            mm = re.fullmatch(r"[\w:<>, ]+?\s+(\w+)\s*(\[\s*\w+\s*\])*", decl)
            if not mm:
                sys.exit("idl_fields.py: cannot read the member '%s' of struct %s" % (decl, m.group(1)))
            members.append(mm.group(1))
        out.append((m.group(1), members))
    return out


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: idl_fields.py IDL OUT")
    src, dst = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
    found = structs(src.read_text())
    if not found:
        sys.exit("idl_fields.py: no struct in %s" % src)
    lines = ["// Generated from %s by idl/idl_fields.py: do not edit." % src.name, "#pragma once", "",
             "#define NANOMRAC_IDL_STRUCTS(X) " + " ".join("X(%s)" % s for s, _ in found)]
    for s, members in found:
        lines.append("#define NANOMRAC_IDL_FIELDS_%s(F) %s" % (s, " ".join("F(%s)" % f for f in members)))
    found_enums = enums(src.read_text())
    lines.append("#define NANOMRAC_IDL_ENUMS(X) " + " ".join("X(%s)" % e for e, _ in found_enums))
    for e, names in found_enums:
        lines.append("#define NANOMRAC_IDL_ENUMERATORS_%s(F) %s" % (e, " ".join("F(%s)" % n for n in names)))
    text = "\n".join(lines) + "\n"
    if not dst.exists() or dst.read_text() != text:
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_text(text)


if __name__ == "__main__":
    main()
