"""A strict reader of the small part of proto3 that ``sil/wire/messages.proto`` is written in.

There is no ``protoc`` on the machines, and the schema needs none: the file is read into a
:class:`~google.protobuf.descriptor_pb2.FileDescriptorProto`, which a descriptor pool takes as
it is.  The subset, in EBNF (``//`` and ``/* */`` comments anywhere between tokens)::

    file    = "syntax" "=" '"proto3"' ";" [ "package" name ";" ] { message }
    message = "message" ident "{" { field } "}"
    field   = [ "repeated" ] type ident "=" number ";"
    type    = scalar | name of a message of this file (bare, or with its package)

with ``scalar`` one of proto3's scalar types (``double``, ``uint64``, ``bool``, ``string``,
``bytes``, ...).  Anything else (imports, options, enums, ``oneof``, maps, nested messages,
``optional``, field options, ``reserved``) is refused with its line and column, never skipped:
what the reader cannot express must not silently drop out of the schema.  Comments are not
kept in the descriptor (the logs' schemas never carried them).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from google.protobuf import descriptor_pb2

__all__ = ["ProtoSchemaError", "parse_proto"]

_F = descriptor_pb2.FieldDescriptorProto
#: proto3's scalar types and their descriptor types.
SCALAR_TYPES: dict[str, int] = {
    "double": _F.TYPE_DOUBLE, "float": _F.TYPE_FLOAT,
    "int32": _F.TYPE_INT32, "int64": _F.TYPE_INT64,
    "uint32": _F.TYPE_UINT32, "uint64": _F.TYPE_UINT64,
    "sint32": _F.TYPE_SINT32, "sint64": _F.TYPE_SINT64,
    "fixed32": _F.TYPE_FIXED32, "fixed64": _F.TYPE_FIXED64,
    "sfixed32": _F.TYPE_SFIXED32, "sfixed64": _F.TYPE_SFIXED64,
    "bool": _F.TYPE_BOOL, "string": _F.TYPE_STRING, "bytes": _F.TYPE_BYTES,
}
#: Words of the full language this reader refuses (where a statement or a field may start).
_UNSUPPORTED = frozenset({
    "import", "option", "enum", "service", "rpc", "oneof", "map", "optional", "required",
    "reserved", "extend", "extensions", "group", "edition",
})
_FIELD_NUMBER_MAX = 2**29 - 1
_RESERVED_NUMBERS = range(19000, 20000)  # protobuf's own

_TOKEN = re.compile(
    r"""(?P<space>\s+)
      | (?P<comment>//[^\n]*|/\*.*?\*/)
      | (?P<open_comment>/\*)
      | (?P<name>\.?[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)
      | (?P<number>\d+)
      | (?P<string>"[^"\n]*")
      | (?P<symbol>[{}=;])
      | (?P<other>.)""",
    re.VERBOSE | re.DOTALL | re.ASCII,
)
_IDENT = re.compile(r"[A-Za-z_]\w*", re.ASCII)


class ProtoSchemaError(ValueError):
    """The schema text is not in the subset :func:`parse_proto` reads (``source:line:col: why``)."""


@dataclass(frozen=True)
class _Token:
    kind: str
    text: str
    line: int
    column: int


@dataclass(frozen=True)
class _Field:
    message: str
    label: int
    type_name: str
    type_at: _Token
    name: str
    number: int


def _tokens(text: str, source: str) -> list[_Token]:
    """The tokens of ``text`` (spaces and comments dropped), each with its line and column."""
    out: list[_Token] = []
    line, line_start = 1, 0
    for match in _TOKEN.finditer(text):
        kind, value = match.lastgroup or "other", match.group()
        token = _Token(kind, value, line, match.start() - line_start + 1)
        if kind == "open_comment":
            raise ProtoSchemaError(f"{source}:{line}:{token.column}: unterminated /* comment")
        if kind not in ("space", "comment"):
            out.append(token)
        newlines = value.count("\n")
        if newlines:
            line += newlines
            line_start = match.start() + value.rindex("\n") + 1
    out.append(_Token("end", "end of file", line, len(text) - line_start + 1))
    return out


class _Reader:
    """Recursive descent over the tokens of one file, building its descriptor."""

    def __init__(self, text: str, source: str) -> None:
        self._source = source
        self._tokens = _tokens(text, source)
        self._at = 0

    def error(self, token: _Token, why: str) -> ProtoSchemaError:
        return ProtoSchemaError(f"{self._source}:{token.line}:{token.column}: {why}")

    def _peek(self) -> _Token:
        return self._tokens[self._at]

    def _next(self) -> _Token:
        token = self._tokens[self._at]
        self._at += 1
        return token

    def _expect(self, text: str, after: str) -> _Token:
        token = self._next()
        if token.text != text or token.kind not in ("name", "symbol", "string"):
            raise self.error(token, f"expected {text!r} {after}, found {token.text!r}")
        return token

    def _ident(self, what: str) -> _Token:
        token = self._next()
        self._refuse_unsupported(token)
        if token.kind != "name" or not _IDENT.fullmatch(token.text):
            raise self.error(token, f"expected {what} (a plain identifier), found {token.text!r}")
        return token

    def _refuse_unsupported(self, token: _Token) -> None:
        if token.kind == "name" and token.text in _UNSUPPORTED:
            raise self.error(
                token,
                f"{token.text!r} is outside the subset this reader supports (messages of "
                "scalar, string, bytes, bool and message fields, repeated or not)",
            )

    def read(self, name: str) -> descriptor_pb2.FileDescriptorProto:
        """The descriptor of the whole file, registered under ``name``."""
        package = self._header()
        messages: dict[str, list[_Field]] = {}
        while self._peek().kind != "end":
            keyword = self._next()
            self._refuse_unsupported(keyword)
            if keyword.text == "package":
                raise self.error(keyword, "'package' must come once, right after the syntax")
            if keyword.text != "message":
                raise self.error(keyword, f"expected 'message', found {keyword.text!r}")
            title = self._ident("a message name")
            if title.text in messages:
                raise self.error(title, f"message {title.text} is declared twice")
            messages[title.text] = self._message_body(title.text)
        return self._descriptor(name, package, messages)

    def _header(self) -> str:
        """Read ``syntax = "proto3";`` and the optional package; the package ('' if none)."""
        self._expect("syntax", "first (the file must start with syntax = \"proto3\";)")
        self._expect("=", "after 'syntax'")
        syntax = self._next()
        if syntax.text != '"proto3"':
            raise self.error(syntax, f'only syntax "proto3" is supported, found {syntax.text}')
        self._expect(";", "after the syntax")
        if self._peek().text != "package":
            return ""
        self._next()
        return self._package()

    def _descriptor(self, name: str, package: str,
                    messages: dict[str, list[_Field]]) -> descriptor_pb2.FileDescriptorProto:
        """The file descriptor of the messages read, their message types resolved."""
        file_proto = descriptor_pb2.FileDescriptorProto(name=name, package=package,
                                                        syntax="proto3")
        prefix = f".{package}." if package else "."
        for title, fields in messages.items():
            message = file_proto.message_type.add(name=title)
            for f in fields:
                field = message.field.add(name=f.name, number=f.number, label=f.label)
                if f.type_name in SCALAR_TYPES:
                    field.type = SCALAR_TYPES[f.type_name]
                else:
                    field.type = _F.TYPE_MESSAGE
                    field.type_name = prefix + self._message_name(f, package, messages)
        return file_proto

    def _package(self) -> str:
        token = self._next()
        if token.kind != "name" or token.text.startswith("."):
            raise self.error(token, f"expected a package name, found {token.text!r}")
        self._expect(";", "after the package name")
        return token.text

    def _message_body(self, title: str) -> list[_Field]:
        self._expect("{", f"after 'message {title}'")
        fields: list[_Field] = []
        while self._peek().text != "}" or self._peek().kind != "symbol":
            if self._peek().kind == "end":
                raise self.error(self._peek(), f"message {title} is not closed with '}}'")
            if self._peek().text == "message":
                raise self.error(self._peek(), f"nested messages are not supported: declare it "
                                               f"outside message {title}")
            field = self._field(title)
            for other in fields:
                if other.name == field.name:
                    raise self.error(field.type_at, f"{title}.{field.name} is declared twice")
                if other.number == field.number:
                    raise self.error(field.type_at, f"number {field.number} of {title}."
                                                    f"{field.name} is already {title}."
                                                    f"{other.name}'s")
            fields.append(field)
        self._next()
        return fields

    def _field(self, title: str) -> _Field:
        label = _F.LABEL_OPTIONAL
        if self._peek().text == "repeated":
            self._next()
            label = _F.LABEL_REPEATED
        type_at = self._next()
        self._refuse_unsupported(type_at)
        if type_at.kind != "name":
            raise self.error(type_at, f"expected a field type in message {title}, "
                                      f"found {type_at.text!r}")
        name = self._ident("a field name")
        self._expect("=", f"after field {title}.{name.text}")
        number = self._next()
        if number.kind != "number" or (number.text.startswith("0") and number.text != "0"):
            raise self.error(number, f"expected the number of {title}.{name.text} (decimal, "
                                     f"no leading zero), found {number.text!r}")
        value = int(number.text)
        if not 1 <= value <= _FIELD_NUMBER_MAX or value in _RESERVED_NUMBERS:
            raise self.error(number, f"field number {value} of {title}.{name.text} is not "
                                     f"allowed (1..{_FIELD_NUMBER_MAX}, not 19000..19999)")
        self._expect(";", f"after field {title}.{name.text} = {value}")
        return _Field(title, label, type_at.text, type_at, name.text, value)

    def _message_name(self, field: _Field, package: str, messages: dict[str, list[_Field]]) -> str:
        """The message a field's type names (bare, ``package.Name`` or ``.package.Name``)."""
        name = field.type_name
        for prefix in (f".{package}.", f"{package}."):
            if package and name.startswith(prefix):
                name = name[len(prefix):]
                break
        if name not in messages:
            raise self.error(field.type_at, f"unknown type {field.type_name!r} of field "
                                            f"{field.message}.{field.name} (neither a scalar "
                                            "type nor a message of this file)")
        return name


def parse_proto(
    text: str, name: str, source: str = "<proto>"
) -> descriptor_pb2.FileDescriptorProto:
    """Read a proto3 schema of the supported subset into its file descriptor.

    Parameters
    ----------
    text
        The ``.proto`` text.
    name
        The file descriptor's name (what a descriptor pool, and a log's schema, call it).
    source
        Where the text comes from, for the error messages.

    Returns
    -------
    FileDescriptorProto
        Its messages and fields in the order written, each field with its own number; a
        message-typed field refers to its type by full name (``.package.Name``).

    Raises
    ------
    ProtoSchemaError
        At the first construct outside the subset, or a type, name or number that is wrong
        (``source:line:column: why``).
    """
    return _Reader(text, source).read(name)
