"""The reader of the proto3 subset (sil.wire.proto_schema): what it reads, and what it refuses."""

from __future__ import annotations

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from sil.wire.proto_schema import ProtoSchemaError, parse_proto

_F = descriptor_pb2.FieldDescriptorProto
HEAD = 'syntax = "proto3";\npackage demo;\n'


def parse(body: str, head: str = HEAD) -> descriptor_pb2.FileDescriptorProto:
    return parse_proto(head + body, "demo.proto", source="demo.proto")


def test_fields_keep_their_written_numbers_order_and_types() -> None:
    proto = parse("""
        // a comment
        message Sample {
          repeated Part parts = 7;  /* a message declared further down */
          double t = 2;
          bytes raw = 1;
          repeated .demo.Part more = 3;
          demo.Part one = 4;
        }
        message Part { bool ok = 1; string name = 2; sfixed64 big = 536870911; }
    """)
    assert (proto.name, proto.package, proto.syntax) == ("demo.proto", "demo", "proto3")
    sample, part = proto.message_type
    assert [(f.name, f.number, f.label, f.type, f.type_name) for f in sample.field] == [
        ("parts", 7, _F.LABEL_REPEATED, _F.TYPE_MESSAGE, ".demo.Part"),
        ("t", 2, _F.LABEL_OPTIONAL, _F.TYPE_DOUBLE, ""),
        ("raw", 1, _F.LABEL_OPTIONAL, _F.TYPE_BYTES, ""),
        ("more", 3, _F.LABEL_REPEATED, _F.TYPE_MESSAGE, ".demo.Part"),
        ("one", 4, _F.LABEL_OPTIONAL, _F.TYPE_MESSAGE, ".demo.Part"),
    ]
    assert [f.type for f in part.field] == [_F.TYPE_BOOL, _F.TYPE_STRING, _F.TYPE_SFIXED64]
    assert not any(f.HasField("json_name") or f.HasField("proto3_optional")
                   for m in proto.message_type for f in m.field)


def test_what_it_reads_is_a_working_message_type() -> None:
    pool = descriptor_pool.DescriptorPool()
    pool.Add(parse("message M { uint32 a = 2; repeated string b = 1; }"))
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("demo.M"))
    message = cls(a=5, b=["x"])
    assert message.SerializeToString() == b"\x0a\x01x\x10\x05"  # field 1 first, then 2


def test_a_file_without_package() -> None:
    proto = parse("message A { B b = 1; } message B {}", head='syntax = "proto3";')
    assert proto.package == "" and proto.message_type[0].field[0].type_name == ".B"


@pytest.mark.parametrize(("text", "where", "why"), [
    ("message A {}", "1:1", "expected 'syntax'"),
    ('syntax = "proto2"; message A {}', "1:10", 'only syntax "proto3"'),
    (HEAD + "import \"x.proto\";", "3:1", "'import' is outside the subset"),
    (HEAD + "option java_package = \"x\";", "3:1", "'option' is outside the subset"),
    (HEAD + "enum E { A = 0; }", "3:1", "'enum' is outside the subset"),
    (HEAD + "message A {\n  optional double x = 1;\n}", "4:3", "'optional' is outside"),
    (HEAD + "message A {\n  map<string, double> m = 1;\n}", "4:3", "'map' is outside"),
    (HEAD + "message A {\n  oneof o { double x = 1; }\n}", "4:3", "'oneof' is outside"),
    (HEAD + "message A {\n  reserved 2;\n}", "4:3", "'reserved' is outside"),
    (HEAD + "message A {\n  message B {}\n}", "4:3", "nested messages are not supported"),
    (HEAD + "message A {\n  double x = 1 [deprecated = true];\n}", "4:16", "expected ';'"),
    (HEAD + "message A {\n  double x = 1;\n  double x = 2;\n}", "5:3", "A.x is declared twice"),
    (HEAD + "message A {\n  double x = 1;\n  double y = 1;\n}", "5:3",
     "number 1 of A.y is already A.x's"),
    (HEAD + "message A {}\nmessage A {}", "4:9", "message A is declared twice"),
    (HEAD + "message A {\n  double x = 0;\n}", "4:14", "field number 0"),
    (HEAD + "message A {\n  double x = 19000;\n}", "4:14", "not 19000..19999"),
    (HEAD + "message A {\n  double x = 536870912;\n}", "4:14", "field number 536870912"),
    (HEAD + "message A {\n  double x = 012;\n}", "4:14", "no leading zero"),
    (HEAD + "message A {\n  double x = -1;\n}", "4:14", "expected the number of A.x"),
    (HEAD + "message A {\n  Missing m = 1;\n}", "4:3", "unknown type 'Missing' of field A.m"),
    (HEAD + "message A {\n  other.A m = 1;\n}", "4:3", "unknown type 'other.A'"),
    (HEAD + "message A {\n  double x = 1;\n", "5:1", "message A is not closed"),
    (HEAD + "message A { double x = 1; } /* open", "3:29", "unterminated /* comment"),
    (HEAD + "message a.b {}", "3:9", "a message name"),
    (HEAD + "package again;", "3:1", "'package' must come once"),
    (HEAD + "service S {}", "3:1", "'service' is outside"),
    (HEAD + "messages A {}", "3:1", "expected 'message', found 'messages'"),
])
def test_anything_outside_the_subset_is_refused_where_it_is(text: str, where: str,
                                                            why: str) -> None:
    with pytest.raises(ProtoSchemaError) as error:
        parse_proto(text, "demo.proto", source="demo.proto")
    assert str(error.value).startswith(f"demo.proto:{where}: "), str(error.value)
    assert why in str(error.value)
