#!/usr/bin/env python3
"""No production function longer than LIMIT (80) lines: every .cpp and .h under actor/,
learner/, replay/, common/ and deploy/ (tests/ is not production code) is scanned for
function bodies, and each one longer than the limit is listed.

How a function is measured: from the line of its body's opening brace to the line of its
closing brace, both included (`void f() {` + 78 lines + `}` is 80 lines). A multi-line
signature or constructor initializer list above the brace is not counted, so this reads a
little shorter than ctags' line..end, which starts at the signature. Everything inside the
body belongs to the function: nested blocks, lambdas, local classes and their members,
braced initializers; so do the handlers of a function-try-block (`void f() try {...}
catch (...) {...}` runs from the try's brace to the last handler's). On this tree the
measure agrees with ctags (--fields=+ne --c++-kinds=f) for every function whose signature
is one line; ctags lists lambdas as functions of their own.

What counts as a function body: a `{` outside any function, after a declaration head that
has a parameter list `name(...)` at its top level (not inside template arguments), no `=`
before it (a namespace-scope `name = [...](...) {` lambda counts, named after the
variable), and no `namespace`, `class`, `struct`, `union`, `enum` or `extern` in front.
Braces of namespaces, classes, enums, `extern "C"` and initializers (`int a[] = {...}`,
`Rgb kSky{...}`, `member_{...}` in a constructor's initializer list) are not functions.

How the source is read: a small scanner, Python stdlib only. Comments, string literals
(raw strings included) and character literals are blanked first (a `'` inside a number is
a digit separator, not a literal), and preprocessor lines are dropped; both branches of an
#if are scanned, so a brace opened in one branch and closed in another is reported as a
scanner error (the check fails rather than guess). SELF_TEST below, checked on every run,
holds the cases the scanner must get right.

Usage: check_function_length.py SOURCE_DIR [--limit N] [--list N]
  --list N  also print the N longest functions (for a look, not a failure)
Exits 1 listing `file:line name length` (line: where the function's name is) for every
function over the limit and not in ALLOWED, or any file the scanner cannot balance.
"""
import argparse
import os
import re
import sys

LIMIT = 80
FOLDERS = ("actor", "learner", "replay", "common", "deploy")

# Functions allowed to be longer: (path, name as reported) -> why. Only for a function that
# is a pure data table (an environment's geometry, a list of names), never for logic.
ALLOWED = {}

TYPE_KEYWORDS = ("namespace", "class", "struct", "union", "enum", "extern")
# Words that take a parenthesised argument without being a function's name.
NOT_NAMES = {"alignas", "alignof", "decltype", "sizeof", "noexcept", "throw", "requires",
             "explicit", "__attribute__", "__declspec", "static_assert", "if", "for",
             "while", "switch", "return"}
IDENT = re.compile(r"[A-Za-z_]\w*")


def blank(source):
    """The source with comments, literals and preprocessor lines replaced by spaces; the
    line structure (every newline) is kept."""
    out = []
    i, n = 0, len(source)
    line_start = True  # only whitespace so far on this line
    while i < n:
        c = source[i]
        if c == "\n":
            out.append(c)
            i += 1
            line_start = True
            continue
        if line_start and c == "#":
            # A preprocessor directive, with its backslash continuations.
            while i < n and source[i] != "\n":
                if source[i] == "\\" and i + 1 < n and source[i + 1] == "\n":
                    out.append(" \n")
                    i += 2
                    continue
                out.append(" ")
                i += 1
            continue
        if not c.isspace():
            line_start = False
        if source.startswith("//", i):
            j = source.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
            continue
        if source.startswith("/*", i):
            j = source.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append(_spaces(source[i:j]))
            i = j
            continue
        if c == '"':
            j = _raw_string_end(source, i) or _quoted_end(source, i, '"')
            out.append(" " + _spaces(source[i + 1:j - 1]) + " ")
            i = j
            continue
        if c == "'" and not _digit_separator(source, i):
            j = _quoted_end(source, i, "'")
            out.append(" " + _spaces(source[i + 1:j - 1]) + " ")
            i = j
            continue
        out.append(c)
        i += 1
    return "".join(out)


def _spaces(text):
    return re.sub(r"[^\n]", " ", text)


def _quoted_end(source, i, quote):
    """Index just past the literal opened by the quote at i (escapes honoured)."""
    j = i + 1
    while j < len(source) and source[j] != quote and source[j] != "\n":
        j += 2 if source[j] == "\\" else 1
    return min(j + 1, len(source))


def _raw_string_end(source, i):
    """For R"delim(...)delim" (any encoding prefix), the index just past it; else None."""
    prefix = re.search(r"(?:\b|(?<=\W))(?:u8|u|U|L)?R$", source[max(0, i - 3):i])
    if not prefix:
        return None
    open_paren = source.find("(", i)
    delim = source[i + 1:open_paren]
    end = source.find(")" + delim + '"', open_paren)
    return len(source) if end < 0 else end + len(delim) + 2


def _digit_separator(source, i):
    """A ' inside a number (1'000'000, 0xFF'FF) rather than the start of a char literal."""
    j = i
    while j > 0 and (source[j - 1].isalnum() or source[j - 1] in "_.'"):
        j -= 1
    return j < i and source[j].isdigit()


def line_of(text, pos):
    return text.count("\n", 0, pos) + 1


class Scope:
    def __init__(self, kind, name=None, open_pos=None):
        # "outer" (namespace, class, enum, extern), "function", "inner" (a brace within a
        # function), "init" (an initializer), "pending" and "handler" (see classify).
        self.kind = kind
        self.name = name
        self.open_pos = open_pos
        self.name_pos = open_pos
        self.name_line = None


def top_level(head):
    """The positions in head of characters outside (), [] and template <...>, the
    parentheses of depth 0 included; and whether every ( and [ is closed."""
    parens = angles = 0
    keep = []
    i = 0
    while i < len(head):
        c = head[i]
        if head.startswith("operator", i) and not (i and (head[i - 1].isalnum() or head[i - 1] == "_")):
            # operator(), operator<, operator<<=, operator bool: the symbol is part of the
            # name, not a parenthesis, a template bracket or an assignment.
            m = re.match(r"operator\s*(\(\s*\)|\[\s*\]|[^\s\w(]+|\s+\w[\w\s:<>*&]*?(?=\())", head[i:])
            if m:
                i += m.end()
                continue
        if parens == 0 and angles == 0:
            keep.append(i)
        if c in "([":
            parens += 1
        elif c in ")]":
            parens -= 1
        elif parens == 0 and c == "<":
            angles += 1
        elif parens == 0 and c == ">" and angles > 0 and head[i - 1] != "-":
            angles -= 1
        i += 1
    return keep, parens == 0


def _strip_template(text):
    """text without a leading `template <...>` (balanced brackets) and [[attributes]]."""
    while True:
        text = text.lstrip()
        if text.startswith("[["):
            end = text.find("]]")
            text = text[end + 2:] if end >= 0 else ""
            continue
        m = re.match(r"template\s*<", text)
        if not m:
            return text
        depth, parens, j = 1, 0, m.end()
        while j < len(text) and depth:
            parens += {"(": 1, ")": -1}.get(text[j], 0)
            if parens == 0:
                depth += {"<": 1, ">": -1}.get(text[j], 0)
            j += 1
        text = text[j:]


def classify(head, head_pos):
    """What the `{` after `head` opens at namespace or class scope: ("outer", None),
    ("init", None), ("pending", None) for a brace inside the head that does not end it (a
    default argument's `{}`, a member's `{...}` in an initializer list), ("handler", None)
    for a `catch` after a function-try-block, or ("function", (name, position of name))."""
    text = re.sub(r"\b(public|private|protected)\s*:(?!:)", lambda m: " " * len(m.group()), head)
    first = IDENT.match(_strip_template(text))
    if first and first.group() == "catch":  # a handler of a function-try-block
        return "handler", None
    if first and first.group() in TYPE_KEYWORDS:
        return "outer", None
    if first and first.group() in ("typedef", "using"):
        return "init", None
    keep, balanced = top_level(text)
    if not balanced:  # a brace inside the head's parentheses: `f(Options o = {})`
        return "pending", None
    kept = set(keep)
    flat = "".join(c if k in kept else "\0" for k, c in enumerate(text))
    eq = re.search(r"(?<![=!<>])=(?!=)", flat)
    if eq:
        rest = text[eq.end():].lstrip()
        if rest.startswith("["):  # a lambda at namespace scope: a function of its own
            names = IDENT.findall(text[:eq.start()])
            name = names[-1] if names else "lambda"
            return "function", (name, head_pos + text.rfind(name, 0, eq.start()))
        return "init", None
    # The parameter list: the first depth-0 "(" that follows a name.
    for k in keep:
        if text[k] != "(":
            continue
        before = text[:k].rstrip()
        m = re.search(r"((?:[A-Za-z_]\w*\s*::\s*)*~?\s*(?:operator\b.*|[A-Za-z_]\w*))$", before)
        if not m:
            continue
        name = re.sub(r"\s+", "", m.group(1))
        if name.split("::")[-1] in NOT_NAMES:
            continue
        close = _matching_paren(text, k)
        tail = text[close + 1:]
        if _in_member_init(tail):
            return "pending", None
        return "function", (name, head_pos + m.start(1))
    return "init", None


def _matching_paren(text, k):
    depth = 0
    for j in range(k, len(text)):
        if text[j] == "(":
            depth += 1
        elif text[j] == ")":
            depth -= 1
            if depth == 0:
                return j
    return len(text)


def _in_member_init(tail):
    """After a constructor's parameter list: does the tail end inside `: a_(x), b_` (so the
    brace being opened is b_'s initializer, not the body)?"""
    colon = re.search(r"(?<!:):(?!:)", tail)
    if not colon:
        return False
    items = tail[colon.end():]
    depth = 0
    last = []
    for c in items:
        if c in "({[":
            depth += 1
        elif c in ")}]":
            depth -= 1
        if depth == 0 and c == ",":
            last = []
        else:
            last.append(c)
    item = "".join(last).strip()
    return bool(re.fullmatch(r"[A-Za-z_][\w:]*(\s*<.*>)?", item, flags=re.S))


def functions(source):
    """[(name, name line, length in lines)] of every function body in source; raises
    ValueError when the braces do not balance."""
    text = blank(source)
    found = []
    opened = []  # the opening brace of each function in found
    stack = [Scope("outer")]
    head_start = 0  # where the current declaration head starts (outside functions)
    for pos, c in enumerate(text):
        if c not in "{};":
            continue
        top = stack[-1]
        if c == ";":
            if top.kind == "outer":
                head_start = pos + 1
            continue
        if c == "{":
            if top.kind in ("function", "inner"):
                stack.append(Scope("inner"))
                continue
            if top.kind in ("init", "pending"):
                stack.append(Scope("init"))
                continue
            kind, named = classify(text[head_start:pos], head_start)
            scope = Scope(kind, open_pos=pos)
            if named:
                scope.name, scope.name_pos = named
            if kind == "handler":
                if not found:
                    raise ValueError(f"line {line_of(text, pos)}: a catch handler after no function")
                # `void f() try { ... } catch (...) { ... }`: the handlers are f's too, so f
                # runs from its try block's brace to the last handler's closing brace.
                name, name_line, _ = found.pop()
                scope = Scope("function", name, open_pos=opened.pop())
                scope.name_line = name_line
            stack.append(scope)
            if kind == "outer":
                head_start = pos + 1
            continue
        # c == "}"
        if len(stack) == 1:
            raise ValueError(f"line {line_of(text, pos)}: a '}}' closes nothing")
        closed = stack.pop()
        if closed.kind == "function":
            length = line_of(text, pos) - line_of(text, closed.open_pos) + 1
            found.append((closed.name, closed.name_line or line_of(text, closed.name_pos), length))
            opened.append(closed.open_pos)
        if closed.kind in ("outer", "function") or (closed.kind == "init" and stack[-1].kind == "outer"):
            head_start = pos + 1
    if len(stack) != 1:
        raise ValueError(f"line {line_of(text, stack[-1].open_pos)}: a '{{' is never closed")
    return found


# The scanner checked on every run against the cases it must get right: (name, length).
SELF_TEST = r"""
namespace a { namespace {
constexpr int kTable[] = {1, 2,
    3};
struct Rgb { int r, g, b; };
constexpr Rgb kSky{215, 215, 255};
}  // namespace
enum class Kind : int { kA, kB };
extern "C" { int c_function(int); }
class Widget : public Base {
 public:
  explicit Widget(Options o = {}) : x_{1}, y_(o.y), z_(std::vector<int>{}) {
    auto lambda = [&](int v) {
      if (v) { return '{'; }
      return '}';
    };
  }
  int inline_member() const { return 1'000'000; }
  bool operator()(int a, int b) const noexcept { return a < b; }
 private:
  std::array<int, 2> x_{};
  std::function<void(int)> callback_{};
};
auto trailing(int v) -> std::vector<int> {
  const char* s = "}}} // /* \" {";
  const char* r = R"x(}} " })x";
  /* } */ // }
  return {v};
}
void guarded() try {
  work();
} catch (const std::exception& e) {
  handle();
}
template <typename T, typename = std::enable_if_t<(sizeof(T) > 1)>>
struct Holder {
  T get() { return t; }
  T t;
};
}  // namespace a
"""
SELF_TEST_EXPECTED = [("Widget", 6), ("inline_member", 1), ("operator()", 1),
                      ("trailing", 6), ("guarded", 5), ("get", 1)]


def production_files(root):
    for top in FOLDERS:
        for folder, dirs, files in os.walk(os.path.join(root, top)):
            dirs.sort()
            for name in sorted(files):
                if name.endswith((".cpp", ".h")):
                    yield os.path.relpath(os.path.join(folder, name), root)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source_dir")
    parser.add_argument("--limit", type=int, default=LIMIT)
    parser.add_argument("--list", type=int, default=0, metavar="N")
    args = parser.parse_args()

    measured = [(name, length) for name, _, length in functions(SELF_TEST)]
    if measured != SELF_TEST_EXPECTED:
        print(f"the scanner fails its self-test: {measured}, expected {SELF_TEST_EXPECTED}")
        return 1

    bad, everything = [], []
    for rel in production_files(args.source_dir):
        with open(os.path.join(args.source_dir, rel), errors="replace") as f:
            source = f.read()
        try:
            found = functions(source)
        except ValueError as e:
            bad.append(f"{rel}: the scanner cannot balance the braces ({e})")
            continue
        for name, line, length in found:
            everything.append((length, rel, line, name))
            if length > args.limit and (rel, name) not in ALLOWED:
                bad.append(f"{rel}:{line} {name} {length}")

    for length, rel, line, name in sorted(everything, reverse=True)[:args.list]:
        print(f"{length:4d} {rel}:{line} {name}")
    if bad:
        print(f"Functions longer than {args.limit} lines (opening to closing brace; split "
              f"them, or list a pure data table in ALLOWED with the reason):")
        for b in bad:
            print("  " + b)
        return 1
    print(f"{len(everything)} functions, none longer than {args.limit} lines")
    return 0


if __name__ == "__main__":
    sys.exit(main())
