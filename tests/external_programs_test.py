#!/usr/bin/env python3
"""InstallDepsCoversTestPrograms: deploy/install-deps.sh installs every external program the project runs.

Usage: /usr/bin/python3 external_programs_test.py REPO_ROOT [--list]

Reads, without running anything of them, the programs that the tests (Python subprocess calls and
shutil.which, the browser test's child processes and npm modules, CMake's add_test and execute_process
commands, the C++ tests' std::system and popen command lines), .ci/run, README.md's set-up commands, and the
bench/ and deploy/ scripts start (the first word of each simple command: after pipes, &&, ||, ;, $( ),
<( ), inside functions and traps; shell builtins and keywords, the scripts' own functions, variables and
paths inside the repository are not programs; a /usr/bin/ path anywhere is), plus the Python modules the
Python files import and the npm packages the browser test loads. Each program is looked up on the
default PATH (the one a fresh root has, not this shell's), its package found with dpkg -S (the name as
found, then its /usr-merged twin, then its realpath: alternatives links), and the check fails, naming the
program, the file:line that uses it and the package, when that package is neither in install-deps'
`packages` list (nor a direct dependency of one there) nor in Debian's minbase (Priority: required, and
the few important ones it brings), when the program is not installed at all, or when it comes from a package that is not Debian's build
of that name (NodeSource's nodejs ships npm; Debian's does not). Programs install-deps guards with
`command -v PROG || packages+=(PKG)` may come from anywhere. Prints one line per program (--list: every use)
and a summary; exits 1 on any failure.
"""
import ast
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys

# The PATH of a fresh Debian root (root's default), so that this shell's PATH (pyenv, ~/.local) decides nothing.
SYSTEM_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
# debootstrap --variant=minbase: the Priority: required packages (apt among them), their libraries, and these
# Priority: important ones they depend on (a bookworm minbase root's dpkg-query, bench/fresh_root.sh). Not
# the rest of important: procps, iproute2 and the like are not there.
MINBASE_EXTRA = {"adduser", "gpgv", "debian-archive-keyring"}
# Programs that other distributions of a package ship too, so that this machine's owner proves nothing:
# the Debian 12 package that provides each (it must be in install-deps' list or guard).
DEBIAN_PROVIDERS = {"npm": "npm", "node": "nodejs", "kubectl": "kubernetes-client"}
# Used, but not install-deps' to install (each with the reason).
EXEMPT = {
    "sudo": "install-deps runs as root or through sudo; it cannot install sudo itself",
    "systemctl": "install-deps calls it only where systemd runs (/run/systemd/system), which brings it",
}
# Python modules made at run time (protoc's stubs of proto/, tests/navchat_py.py's build_stubs).
GENERATED_MODULES = {"navchat"}

# Keywords after which the next word is a command.
PREFIX_KEYWORDS = {"if", "then", "else", "elif", "do", "while", "until", "!", "{", "time", "coproc"}
BUILTINS = {".", ":", "[", "alias", "bg", "bind", "break", "builtin", "caller", "cd", "command", "compgen",
            "complete", "compopt", "continue", "declare", "dirs", "disown", "echo", "enable", "eval", "exec", "exit",
            "export", "false", "fc", "fg", "getopts", "hash", "help", "history", "jobs", "kill", "let", "local",
            "logout", "mapfile", "popd", "printf", "pushd", "pwd", "read", "readarray", "readonly", "return", "set",
            "shift", "shopt", "source", "suspend", "test", "times", "trap", "true", "type", "typeset", "ulimit",
            "umask", "unalias", "unset", "wait"}
# Programs whose operand is itself a command (their options skipped). chroot is not one: its command is the root's.
WRAPPERS = {"sudo", "env", "timeout", "nohup", "nice", "xargs", "stdbuf", "setsid", "ionice", "taskset"}
PROGRAM = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+-]*$")
ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[[^]]*\])?\+?=")
ABSOLUTE = re.compile(r"(?<![\w./$-])((?:/usr)?/s?bin/[A-Za-z0-9_][A-Za-z0-9_.+-]*)")
SYSTEM_DIRS = ("/usr/bin/", "/bin/", "/usr/sbin/", "/sbin/", "/usr/local/bin/", "/usr/local/sbin/")


class Uses:
    """program -> [(file, line, how)]; modules and npm packages likewise."""

    def __init__(self, root):
        self.root = root
        self.programs, self.modules, self.npm = {}, {}, {}

    def add(self, table, name, path, line, how):
        table.setdefault(name, []).append((os.path.relpath(path, self.root), line, how))

    def program(self, name, path, line, how):
        if name.startswith("/") or PROGRAM.match(name):
            self.add(self.programs, name, path, line, how)


# ---- shell: a tokenizer that hands every $( ), ` `, <( ) and trap/bash -c string back to the parser ----

class Word:
    def __init__(self, raw, literal, line):
        self.raw, self.literal, self.line = raw, literal, line  # literal: None when it holds an expansion

    def __repr__(self):
        return f"Word({self.raw!r})"


def match_close(text, i, open_="(", close=")"):
    """Index just past the `close` matching the `open_` before text[i]; quotes and nesting respected."""
    depth, n = 1, len(text)
    while i < n:
        c = text[i]
        if c == "\\":
            i += 2
            continue
        if c == "'":
            j = text.find("'", i + 1)
            i = n if j < 0 else j + 1
            continue
        if c == '"':
            i = skip_dquote(text, i + 1)
            continue
        if c == "#" and open_ == "(" and (i == 0 or text[i - 1] in " \t\n;(|&"):
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if c == open_:
            depth += 1
        elif c == close:
            depth -= 1
            if depth == 0:
                return i + 1
        i += 1
    return n


def skip_dquote(text, i):
    """Index just past the closing quote of a "..." string that starts before text[i]."""
    n = len(text)
    while i < n:
        c = text[i]
        if c == "\\":
            i += 2
        elif c == '"':
            return i + 1
        elif text.startswith("$(", i):
            i = match_close(text, i + 2)
        elif c == "`":
            j = text.find("`", i + 1)
            i = n if j < 0 else j + 1
        else:
            i += 1
    return n


class ShellScanner:
    """Finds the programs a bash script runs. Heuristic, but it reads the quoting, substitutions,
    heredocs, case patterns and [[ ]] of the project's scripts as bash does."""

    def __init__(self, uses, path, text, base_line=1, functions=None, assigned=None):
        self.uses, self.path = uses, path
        self.functions = functions if functions is not None else set(
            re.findall(r"^\s*(?:function\s+)?([A-Za-z_][\w-]*)\s*\(\)", text, re.M))
        self.assigned = assigned if assigned is not None else self.literal_assignments(text)
        self.text, self.base_line = text, base_line

    @staticmethod
    def literal_assignments(text):
        """VAR -> the literal values the script gives it (VAR=word, VAR="", VAR=${VAR:-word})."""
        out = {}
        for m in re.finditer(r"(?:^|[\s;&|(])([A-Za-z_]\w*)=(\"[^\"$`]*\"|'[^']*'|\$\{\1:-([^}$`]*)\}|[^\s;&|()$`\"']*)(?=[\s;&|)]|$)",
                             text, re.M):
            v = m.group(3) if m.group(3) is not None else m.group(2).strip("\"'")
            out.setdefault(m.group(1), set()).add(v)
        return out

    def nested(self, inner, line):
        ShellScanner(self.uses, self.path, inner, line, self.functions, self.assigned).scan()

    # Tokens: Word, or ("op", text, line).
    def tokens(self):
        text, n = self.text, len(self.text)
        i, line = 0, self.base_line
        heredocs = []  # (delimiter, strip_tabs, expands) waiting for the next newline
        out = []
        while i < n:
            c = text[i]
            if c == "\\" and i + 1 < n and text[i + 1] == "\n":
                i, line = i + 2, line + 1
                continue
            if c in " \t\r":
                i += 1
                continue
            if c == "\n":
                out.append(("op", "nl", line))
                i, line = i + 1, line + 1
                for delim, strip, expands in heredocs:
                    body_start, body_line = i, line
                    while i < n:
                        j = text.find("\n", i)
                        j = n if j < 0 else j
                        ln = text[i:j]
                        i, line = j + 1, line + 1
                        if (ln.lstrip("\t") if strip else ln) == delim:
                            break
                    if expands:
                        self.substitutions(text[body_start:i], body_line)
                heredocs = []
                continue
            if c == "#":
                j = text.find("\n", i)
                i = n if j < 0 else j
                continue
            if text.startswith("((", i) and (not out or isinstance(out[-1], tuple) or out[-1].literal == "for"):
                j = match_close(text, i + 2)
                j = j + 1 if j < n and text[j] == ")" else j
                self.substitutions(text[i + 2:j], line)
                line += text.count("\n", i, j)
                out.append(("op", "arith", line))
                i = j
                continue
            op = re.match(r"\d*(<<<|<<-|<<|>>|&>>|&>|>&|<&|>\||<>|>|<)|;;&|;;|;&|&&|\|\||\|&|[;&|()]", text[i:])
            if op and not text.startswith(("<(", ">("), i):
                tok = op.group(0)
                i += len(tok)
                kind = "redir" if op.group(1) else "op"
                out.append((kind, tok, line))
                if op.group(1) in ("<<", "<<-"):
                    m = re.match(r"\s*(['\"]?)([^\s'\";&|<>()]+)\1", text[i:])
                    if m:
                        heredocs.append((m.group(2), op.group(1) == "<<-", not m.group(1)))
                        i += m.end()
                continue
            word, i, line = self.word(i, line)
            out.append(word)
        return out

    def word(self, i, line):
        """One word from text[i]; returns (Word, next index, line)."""
        text, n = self.text, len(self.text)
        start, start_line, literal, expands = i, line, [], False
        while i < n:
            c = text[i]
            if c in " \t\r\n;&|<>()" and not (c in "<>" and text.startswith("(", i + 1)):
                if c == "(" and ASSIGNMENT.match("".join(literal)) and "".join(literal).endswith("="):
                    j = match_close(text, i + 1)  # an array: its words are arguments, its $( ) commands
                    self.substitutions(text[i + 1:j - 1], line)
                    line += text.count("\n", i, j)
                    i, expands = j, True
                    continue
                break
            if c == "\\":
                if i + 1 < n and text[i + 1] == "\n":
                    i, line = i + 2, line + 1
                    continue
                literal.append(text[i + 1:i + 2])
                i += 2
            elif c == "'":
                j = text.find("'", i + 1)
                j = n if j < 0 else j
                literal.append(text[i + 1:j])
                line += text.count("\n", i, j)
                i = j + 1
            elif c == '"':
                j = skip_dquote(text, i + 1)
                inner = text[i + 1:j - 1] if j <= n and text[j - 1:j] == '"' else text[i + 1:j]
                if "$" in inner or "`" in inner:
                    expands = True
                    self.substitutions(inner, line)
                literal.append(re.sub(r'\\([$`"\\\n])', r"\1", inner))
                line += text.count("\n", i, j)
                i = j
            elif text.startswith("$((", i):
                j = match_close(text, i + 3)
                j = j + 1 if j < n and text[j] == ")" else j
                self.substitutions(text[i + 3:j], line)
                line += text.count("\n", i, j)
                i, expands = j, True
            elif text.startswith(("$(", "<(", ">("), i):
                j = match_close(text, i + 2)
                self.nested(text[i + 2:j - 1], line)
                line += text.count("\n", i, j)
                i, expands = j, True
            elif c == "`":
                j = text.find("`", i + 1)
                j = n if j < 0 else j
                self.nested(text[i + 1:j], line)
                line += text.count("\n", i, j)
                i, expands = j + 1, True
            elif text.startswith("${", i):
                j = match_close(text, i + 2, "{", "}")
                self.substitutions(text[i + 2:j - 1], line)
                i, expands = j, True
            elif c == "$":
                i, expands = i + 2, True
            else:
                literal.append(c)
                i += 1
        return Word(text[start:i], None if expands else "".join(literal), start_line), i, line

    def substitutions(self, text, line):
        """The commands of every $( ) and ` ` in text (an expanding string, a heredoc, arithmetic)."""
        i = 0
        while True:
            m = re.compile(r"\$\((?!\()|`").search(text, i)
            if not m:
                return
            if m.group(0) == "`":
                j = text.find("`", m.end())
                j = len(text) if j < 0 else j
                self.nested(text[m.end():j], line + text.count("\n", 0, m.start()))
                i = j + 1
            else:
                j = match_close(text, m.end())
                self.nested(text[m.end():j - 1], line + text.count("\n", 0, m.start()))
                i = j

    def scan(self):
        toks = self.tokens()
        cmd, in_dbracket = [], False
        case_pattern = []  # a stack: True while the next words up to `)` are a case pattern
        k = 0
        while k < len(toks):
            t = toks[k]
            if isinstance(t, Word):
                cmd.append(t)
                k += 1
                continue
            kind, tok, line = t
            if kind == "redir":
                k += 2 if k + 1 < len(toks) and isinstance(toks[k + 1], Word) else 1
                continue
            if tok == "(" and len(cmd) == 1 and k + 1 < len(toks) and toks[k + 1][1:2] == (")",):
                cmd = []  # NAME() { ...: a function definition
                k += 2
                continue
            if case_pattern and case_pattern[-1] and tok in (")", "("):
                case_pattern[-1] = tok == "("
                cmd = []
                k += 1
                continue
            in_dbracket = self.command(cmd, in_dbracket, case_pattern)
            if tok in (";;", ";&", ";;&") and case_pattern:
                case_pattern[-1] = True
            cmd = []
            k += 1
        self.command(cmd, in_dbracket, case_pattern)

    def command(self, words, in_dbracket, case_pattern):
        """Records the program of one simple command; returns whether a [[ ]] is still open."""
        if not words:
            return in_dbracket
        lits = [w.literal for w in words]
        if in_dbracket:
            return "]]" not in lits
        if case_pattern and case_pattern[-1]:
            if lits[0] == "esac":
                case_pattern.pop()
                return False
            return in_dbracket  # a pattern's words, up to the `)`
        i = 0
        while i < len(words):
            w, lit = words[i], lits[i]
            if ASSIGNMENT.match(w.raw):
                name, _, value = w.raw.partition("=")
                if name in ("CC", "CXX") and PROGRAM.match(value):
                    self.uses.program(value, self.path, w.line, "compiler")
                i += 1
                continue
            if lit == "esac" and case_pattern:
                case_pattern.pop()
                i += 1
                continue
            if lit == "case":
                case_pattern.append(True)
                return False
            if lit in ("for", "select", "function", "in"):
                return False
            if lit == "[[":
                return "]]" not in lits[i:]
            if lit in PREFIX_KEYWORDS or lit in ("fi", "done", "}", "-p"):
                i += 1
                continue
            if lit in ("exec", "builtin"):
                i += 1
                continue
            if lit == "command":
                if i + 1 < len(words) and lits[i + 1] in ("-v", "-V"):
                    return False
                i += 1
                continue
            if lit in ("trap", "eval"):
                for a in words[i + 1:i + 2] if lit == "trap" else words[i + 1:]:
                    if a.literal is not None or lit == "trap":
                        self.nested(a.literal if a.literal is not None else a.raw.strip("'\""), a.line)
                return False
            if lit in BUILTINS:
                return False
            if lit is None:
                # "$SUDO" apt-get ...: a variable whose literal values are all wrappers (or empty) wraps.
                m = re.match(r'^"?\$\{?([A-Za-z_]\w*)\}?"?$', w.raw)
                values = self.assigned.get(m.group(1), set()) if m else set()
                if m and values and values <= WRAPPERS | {""}:
                    for v in values - {""}:
                        self.uses.program(v, self.path, w.line, "shell")
                    i += 1
                    continue
                return False
            if lit in self.functions:
                return False
            if "/" in lit:
                if lit.startswith(SYSTEM_DIRS):
                    self.uses.program(lit, self.path, w.line, "shell")
                    self.after(lit.rsplit("/", 1)[1], words[i + 1:])
                return False
            if not PROGRAM.match(lit):
                return False
            self.uses.program(lit, self.path, w.line, "shell")
            if lit in WRAPPERS:
                i = self.wrapped(lit, words, i + 1)
                continue
            self.after(lit, words[i + 1:])
            return False
        return False

    def wrapped(self, prog, words, i):
        """Index of the command a wrapper runs: past its options (and timeout's duration, env's VAR=x)."""
        with_arg = {"sudo": {"-u", "-g", "-C", "-D", "-h", "-p", "-r", "-t", "-U"}, "timeout": {"-s", "-k", "--signal",
                    "--kill-after"}, "nice": {"-n"}, "xargs": {"-n", "-I", "-L", "-P", "-d", "-s", "-a", "-E"},
                    "ionice": {"-c", "-n", "-p"}, "env": {"-u", "-C", "-S"}, "stdbuf": {"-i", "-o", "-e"}}.get(prog, set())
        while i < len(words) and (words[i].literal or "").startswith("-"):
            i += 2 if words[i].literal in with_arg else 1
        if prog == "timeout" and i < len(words):
            i += 1
        while prog == "env" and i < len(words) and ASSIGNMENT.match(words[i].raw):
            i += 1
        if prog == "taskset" and i < len(words):
            i += 1
        return i

    def after(self, prog, args):
        """bash -c 'STRING' / sh -c: STRING is a script too."""
        if prog in ("bash", "sh", "dash") and len(args) >= 2 and args[0].literal == "-c" and args[1].literal is not None:
            self.nested(args[1].literal, args[1].line)


def scan_shell(uses, path, text=None, base_line=1):
    text = open(path, encoding="utf-8").read() if text is None else text
    m = re.match(r"#!\s*(\S+)(?:\s+(\S+))?", text)
    if m:
        uses.program(m.group(1), path, 1, "shebang")
        if m.group(1).endswith("/env") and m.group(2):
            uses.program(m.group(2), path, 1, "shebang")
    ShellScanner(uses, path, text, base_line).scan()


def scan_readme(uses, path):
    """README.md's set-up commands: the first ```sh block."""
    text = open(path, encoding="utf-8").read()
    m = re.search(r"^```sh\n(.*?)^```", text, re.M | re.S)
    if m:
        scan_shell(uses, path, m.group(1), text.count("\n", 0, m.start(1)) + 1)


# ---- Python: subprocess calls, shutil.which, imports ----

SUBPROCESS = {"run", "Popen", "call", "check_call", "check_output", "getoutput", "getstatusoutput"}
OS_CALLS = {"system", "popen", "execvp", "execlp", "execv", "execl", "execvpe", "execlpe", "spawnlp", "spawnvp",
            "posix_spawnp", "posix_spawn"}


def call_name(node):
    f = node.func
    if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
        return f.value.id, f.attr
    if isinstance(f, ast.Name):
        return None, f.id
    return None, None


def scan_python(uses, path, local, code=None, line0=0):
    text = open(path, encoding="utf-8").read() if code is None else code
    tree = ast.parse(text, path)
    if code is not None:  # python3 -c CODE: only its imports
        for node in ast.walk(tree):
            node.lineno = line0
    strings = {t.id: n.value.value for n in tree.body if isinstance(n, ast.Assign) and isinstance(n.value, ast.Constant)
               and isinstance(n.value.value, str) for t in n.targets if isinstance(t, ast.Name)}
    from_subprocess = {a.asname or a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module == "subprocess"
                       for a in n.names}

    def is_spawn(node):
        mod, name = call_name(node)
        return (mod == "subprocess" and name in SUBPROCESS) or (mod is None and name in from_subprocess & SUBPROCESS) \
            or (mod == "os" and name in OS_CALLS)

    # Wrappers: def run(cmd, **kw): return subprocess.run(cmd, ...) makes run([...]) a spawn too.
    wrappers = set()
    for f in ast.walk(tree):
        if isinstance(f, ast.FunctionDef) and f.args.args:
            first = f.args.args[0].arg
            for c in ast.walk(f):
                if isinstance(c, ast.Call) and is_spawn(c) and c.args and isinstance(c.args[0], ast.Name) \
                        and c.args[0].id == first:
                    wrappers.add(f.name)
    # Names bound by loops over literal strings: for t in ("kubectl", ...): shutil.which(t).
    loop_values = {}
    for n in ast.walk(tree):
        targets = [(n.target, n.iter)] if isinstance(n, ast.For) else \
            [(g.target, g.iter) for g in n.generators] if isinstance(n, (ast.ListComp, ast.SetComp, ast.GeneratorExp, ast.DictComp)) else []
        for target, it in targets:
            if isinstance(target, ast.Name) and isinstance(it, (ast.Tuple, ast.List)):
                loop_values.setdefault(target.id, []).extend(
                    e.value for e in it.elts if isinstance(e, ast.Constant) and isinstance(e.value, str))

    def first_program(arg, line, shell):
        if isinstance(arg, (ast.List, ast.Tuple)) and arg.elts:
            first_program(arg.elts[0], line, False)
            # [python, "-c", CODE]: CODE's imports are the tests' too.
            if len(arg.elts) > 2 and isinstance(arg.elts[1], ast.Constant) and arg.elts[1].value == "-c" and code is None:
                c = arg.elts[2]
                c = c.value if isinstance(c, ast.Constant) else strings.get(c.id) if isinstance(c, ast.Name) else None
                if isinstance(c, str):
                    try:
                        scan_python(uses, path, local, c, line)
                    except SyntaxError:
                        pass
        elif isinstance(arg, ast.BinOp):
            first_program(arg.left, line, shell)
        elif isinstance(arg, ast.Constant) and isinstance(arg.value, str):
            if shell:
                ShellScanner(uses, path, arg.value, line).scan()
            elif "/" not in arg.value or arg.value.startswith(SYSTEM_DIRS):
                uses.program(arg.value, path, line, "subprocess")

    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        mod, name = call_name(node)
        if (is_spawn(node) or (mod is None and name in wrappers)) and node.args:
            shell = mod == "os" and name in ("system", "popen") or name in ("getoutput", "getstatusoutput") or any(
                k.arg == "shell" and isinstance(k.value, ast.Constant) and k.value.value for k in node.keywords)
            first_program(node.args[0], node.lineno, shell)
        if mod == "shutil" and name == "which" and node.args:
            a = node.args[0]
            if isinstance(a, ast.Constant) and isinstance(a.value, str):
                uses.program(a.value, path, node.lineno, "shutil.which")
            elif isinstance(a, ast.Name):
                for v in loop_values.get(a.id, []):
                    uses.program(v, path, node.lineno, "shutil.which")

    for node in ast.walk(tree):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
            [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module else []
        for full in names:
            top = full.split(".")[0]
            if top in sys.stdlib_module_names or top in GENERATED_MODULES or top == "__future__" or top in local:
                continue
            uses.add(uses.modules, top, path, node.lineno, "import")


# ---- JavaScript (the browser test): child processes, npm packages ----

NODE_BUILTINS = {"assert", "buffer", "child_process", "crypto", "events", "fs", "http", "https", "module", "net",
                 "os", "path", "process", "readline", "stream", "url", "util", "zlib", "timers", "worker_threads"}


def scan_js(uses, path):
    text = open(path, encoding="utf-8").read()
    for m in re.finditer(r"\b(?:spawn|spawnSync|execFile|execFileSync)\(\s*(['\"])([^'\"]+)\1", text):
        uses.program(m.group(2), path, text.count("\n", 0, m.start()) + 1, "child_process")
    for m in re.finditer(r"\b(?:exec|execSync)\(\s*(['\"])([^'\"]+)\1", text):
        ShellScanner(uses, path, m.group(2), text.count("\n", 0, m.start()) + 1).scan()
    for m in re.finditer(r"(?:\brequire\(\s*|\bimport\(\s*|\bfrom\s+|^import\s+)(['\"])([^'\"]+)\1", text, re.M):
        spec = m.group(2)
        if spec.startswith(("node:", ".", "/")):
            continue
        name = "/".join(spec.split("/")[:2]) if spec.startswith("@") else spec.split("/")[0]
        if name not in NODE_BUILTINS:
            uses.add(uses.npm, name, path, text.count("\n", 0, m.start()) + 1, "require")


# ---- CMake: add_test / add_custom_command / execute_process commands, find_program ----

def scan_cmake(uses, path, variables):
    text = re.sub(r"#[^\n]*", "", open(path, encoding="utf-8").read())
    for m in re.finditer(r"\bCOMMAND\s+(\S+)", text):
        line = text.count("\n", 0, m.start()) + 1
        word = m.group(1).strip('"')
        v = re.fullmatch(r"\$\{(\w+)\}", word)
        if v and v.group(1) == "CMAKE_COMMAND":
            uses.program("cmake", path, line, "cmake COMMAND")
        elif v and v.group(1) in variables:
            uses.program(variables[v.group(1)], path, line, "cmake COMMAND")
        elif "$" not in word and ("/" not in word or word.startswith(SYSTEM_DIRS)):
            uses.program(word, path, line, "cmake COMMAND")
    for m in re.finditer(r"\bfind_program\(\s*\w+\s+(?:NAMES\s+)?([\w.+-]+)", text):
        uses.program(m.group(1), path, text.count("\n", 0, m.start()) + 1, "find_program")


# ---- C++: the command lines std::system and popen run ----

def cxx_statement(text, ident, before):
    """The text of `... ident = EXPR;` defined before offset `before` (the last such definition)."""
    best = None
    for m in re.finditer(r"\b(?:std::string|auto|std::string_view)\s+%s\s*=" % re.escape(ident), text[:before]):
        best = m
    if not best:
        return None, 0
    j, depth = best.end(), 0
    while j < len(text):
        c = text[j]
        if c == '"':
            j = re.compile(r'"(?:[^"\\\n]|\\.)*"').match(text, j).end()
            continue
        depth += c in "([{"
        depth -= c in ")]}"
        if c == ";" and depth <= 0:
            break
        j += 1
    return text[best.end():j], best.end()


def scan_cxx(uses, path):
    text = open(path, encoding="utf-8", errors="replace").read()
    calls = list(re.finditer(r"(?<![\w.])(?:std::)?(?:system|popen|execlp|execvp)\(", text))
    if not calls:
        return
    exprs = []
    for m in calls:
        j = match_close(text, m.end())
        exprs.append((text[m.end():j - 1], m.end()))
    seen = set()
    k = 0
    while k < len(exprs):
        expr, at = exprs[k]
        k += 1
        for ident in set(re.findall(r"(?<![\w:.\"])([a-z_]\w*)\b(?!\s*\()", re.sub(r'"(?:[^"\\\n]|\\.)*"', '""', expr))):
            if ident in seen or ident in ("c_str", "std", "string"):
                continue
            seen.add(ident)
            defn, where = cxx_statement(text, ident, at)
            if defn is not None:
                exprs.append((defn, where))
        for lm in re.finditer(r'"((?:[^"\\\n]|\\.)*)"', expr):
            s = bytes(lm.group(1), "utf-8").decode("unicode_escape")
            line = text.count("\n", 0, at) + expr.count("\n", 0, lm.start()) + 1
            before = expr[:lm.start()].rstrip()
            # The command line's first piece: the expression's start, or what =, ?: or StrCat( begins.
            starts = not before.rstrip("( ") or before.endswith(("=", "?", "StrCat(", "std::string(")) \
                or (before.endswith(":") and not before.endswith("::"))
            if starts or re.match(r"\s*[A-Za-z_]\w*=\S*\s", s):
                ShellScanner(uses, path, s, line).scan()
            else:  # a piece of a longer line: only what follows its own ; && || | ( starts a command
                sep = re.search(r"(;|&&|\|\||\||\()\s*", s)
                if sep:
                    ShellScanner(uses, path, s[sep.end():], line).scan()


# ---- install-deps' list ----

def parse_install_deps(path):
    """(packages, guards: program -> [packages], line of each package) from deploy/install-deps.sh."""
    text = open(path, encoding="utf-8").read()
    m = re.search(r"^packages=\((.*?)^\)", text, re.M | re.S)
    if not m:
        raise SystemExit(f"FAIL {path}: no `packages=(` ... `)` list")
    packages, lines = [], {}
    first = text.count("\n", 0, m.start(1)) + 1
    for n, ln in enumerate(m.group(1).split("\n")):
        for p in re.sub(r"#.*", "", ln).split():
            packages.append(p)
            lines[p] = first + n
    guards = {}
    for g in re.finditer(r"^\s*command -v (\S+)[^\n|]*\|\|\s*packages\+=\(([^)]*)\)", text, re.M):
        guards[g.group(1)] = g.group(2).split()
    for extra in re.finditer(r"^\s*packages\+=\(([^)]*)\)", text, re.M):
        packages += extra.group(1).split()
    return packages, guards, lines


# ---- dpkg ----

def usr_twin(p):
    for a, b in (("/usr/bin/", "/bin/"), ("/usr/sbin/", "/sbin/"), ("/usr/lib/", "/lib/")):
        if p.startswith(a):
            return b + p[len(a):]
        if p.startswith(b):
            return a + p[len(b):]
    return None


def dpkg_owners(paths):
    """path -> package (the first one dpkg -S names), for those dpkg knows."""
    paths = sorted(set(p for p in paths if p))
    if not paths:
        return {}
    r = subprocess.run(["dpkg-query", "-S", *paths], capture_output=True, text=True)
    out = {}
    for ln in r.stdout.splitlines():
        if ln.startswith("diversion ") or ": " not in ln:
            continue
        pkgs, _, p = ln.rpartition(": ")
        out[p] = pkgs.split(",")[0].strip().split(":")[0]
    return out


def dpkg_fields(pkgs):
    """package -> {status, priority, version, depends}: of the installed packages among pkgs."""
    if not pkgs:
        return {}
    r = subprocess.run(["dpkg-query", "-W", "-f=${Package}\t${db:Status-Abbrev}\t${Priority}\t${Version}\t${Depends}, ${Pre-Depends}\n",
                        *sorted(pkgs)], capture_output=True, text=True)
    out = {}
    for ln in r.stdout.splitlines():
        f = ln.split("\t")
        if len(f) == 5 and f[1].startswith("ii"):
            deps = {re.split(r"[\s(:]", d.split("|")[0].strip())[0] for d in f[4].split(",") if d.strip()}
            out[f[0]] = {"priority": f[2], "version": f[3], "depends": deps - {""}}
    return out


def foreign_builds(pkgs):
    """Installed packages that are not Debian's build of that name (NodeSource's nodejs, which ships npm):
    their maintainer is none of the archive's versions' maintainers. package -> installed maintainer.
    Packages no apt source has (or without apt lists) are not judged here."""
    pkgs = sorted(pkgs)
    if not pkgs or shutil.which("apt-cache") is None:
        return {}
    r = subprocess.run(["dpkg-query", "-W", "-f=${Package}\t${Maintainer}\n", *pkgs], capture_output=True, text=True)
    installed = dict(ln.split("\t", 1) for ln in r.stdout.splitlines() if "\t" in ln)
    r = subprocess.run(["apt-cache", "show", *pkgs], capture_output=True, text=True, env=dict(os.environ, LC_ALL="C"))
    archive = {}
    for record in r.stdout.split("\n\n"):
        fields = dict(re.findall(r"^([\w-]+): (.*)$", record, re.M))
        if "Filename" in fields and "Package" in fields:  # from a source, not dpkg's status
            archive.setdefault(fields["Package"], set()).add(fields.get("Maintainer", ""))
    return {p: m for p, m in installed.items() if p in archive and m not in archive[p]}


# ---- the check ----

def collect(root):
    uses = Uses(root)
    # The repository's files (git's view: tracked and not ignored, so no build folder, no node_modules), else a walk.
    r = subprocess.run(["git", "-C", root, "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                       capture_output=True, text=True) if shutil.which("git") else None
    if r is not None and r.returncode == 0:
        files = sorted(set(os.path.join(root, f) for f in r.stdout.split("\0") if f and os.path.isfile(os.path.join(root, f))))
    else:
        files = []
        for d, subdirs, names in os.walk(root):
            subdirs[:] = sorted(s for s in subdirs if s not in ("node_modules", ".git", "__pycache__")
                                and not (d == root and s.startswith(("build", "out"))))
            files += [os.path.join(d, f) for f in sorted(names)]

    def walk(folder, ends):
        top = os.path.normpath(os.path.join(root, folder))
        return [f for f in files if (top == root or f.startswith(top + os.sep)) and f.endswith(ends)]

    scanned = []
    for p in [os.path.join(root, ".ci", "run")] + [q for f in ("bench", "deploy", "tests") for q in walk(f, (".sh",))]:
        if os.path.exists(p):
            scan_shell(uses, p)
            scanned.append(p)
    scan_readme(uses, os.path.join(root, "README.md"))
    scanned.append(os.path.join(root, "README.md"))
    pys = [q for f in ("tests", "bench", "deploy") for q in walk(f, (".py",))]
    local = {os.path.splitext(os.path.basename(q))[0] for q in pys}  # tests/navchat_py.py, imported by bench/ too
    for p in pys:
        scan_python(uses, p, local)
        scanned.append(p)
    for p in walk("tests", (".mjs", ".js")):
        scan_js(uses, p)
        scanned.append(p)
    top = open(os.path.join(root, "CMakeLists.txt"), encoding="utf-8").read()
    variables = {m.group(1): m.group(2) for m in re.finditer(r'^set\((\w+)\s+"(/[^"]+)"\s+CACHE\s+FILEPATH', top, re.M)}
    for p in walk(".", ("CMakeLists.txt", ".cmake")):
        scan_cmake(uses, p, variables)
        scanned.append(p)
    for p in walk(".", (".cc", ".h")):
        scan_cxx(uses, p)
    # A /usr/bin/ path written anywhere in them (a --plugin= path, a browser's executablePath).
    for p in scanned:
        for n, ln in enumerate(open(p, encoding="utf-8", errors="replace"), 1):
            for m in ABSOLUTE.finditer("" if ln.startswith("#!") else ln):
                uses.program(m.group(1), p, n, "path")
    return uses


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    verbose = "--list" in sys.argv
    root = os.path.abspath(args[0] if args else os.path.join(os.path.dirname(__file__), ".."))
    deps_path = os.path.join(root, "deploy", "install-deps.sh")
    packages, guards, lines = parse_install_deps(deps_path)
    listed = set(packages)
    uses = collect(root)
    failures = []

    def where(name, table):
        f, n, how = table[name][0]
        more = len(table[name]) - 1
        return f"{f}:{n} ({how}{', and %d more use%s' % (more, 's' if more > 1 else '') if more else ''})"

    # Where each program is, and who owns it.
    found = {}
    for prog in uses.programs:
        if prog.startswith("/"):
            found[prog] = prog if os.path.exists(prog) else None
        else:
            found[prog] = shutil.which(prog, path=SYSTEM_PATH)
    candidates = {}
    for prog, p in found.items():
        if p:
            real = os.path.realpath(p)
            candidates[prog] = [p, usr_twin(p), real, usr_twin(real)]
    # Python modules: the file each resolves to under this interpreter (the tests' NAVCHAT_PYTHON).
    module_files = {}
    for mod in uses.modules:
        try:
            spec = importlib.util.find_spec(mod)
        except (ImportError, ValueError):
            spec = None
        origin = spec and (spec.origin if spec.origin not in (None, "namespace") else list(spec.submodule_search_locations)[0])
        module_files[mod] = origin
        if origin:
            real = os.path.realpath(origin)
            candidates["py:" + mod] = [origin, usr_twin(origin), real, usr_twin(real)]
    owners_by_path = dpkg_owners([c for cs in candidates.values() for c in cs])
    owner = {k: next((owners_by_path[c] for c in cs if c in owners_by_path), None) for k, cs in candidates.items()}
    info = dpkg_fields((set(owner.values()) | listed | set(DEBIAN_PROVIDERS.values())) - {None})
    foreign = foreign_builds(set(owner.values()) - {None})
    # A listed package's own dependencies come with it (python3 -> python3-minimal's /usr/bin/python3).
    via = {}
    for p in listed:
        if p in info and p not in foreign:
            for d in info[p]["depends"]:
                via.setdefault(d, p)

    def judge(name, pkg, what):
        """ok reason, or None after recording the failure."""
        if pkg in listed:
            return f"{pkg} (listed, install-deps.sh:{lines.get(pkg, '?')})"
        if pkg in via:
            return f"{pkg} (with {via[pkg]}, listed)"
        pr = info.get(pkg, {}).get("priority", "?")
        if pr == "required" or pkg in MINBASE_EXTRA:
            return f"{pkg} (minbase: {'priority required' if pr == 'required' else 'debootstrap installs it'})"
        failures.append(f"{what} {name}, used at {where(name, uses.modules if what == 'python module' else uses.programs)}: "
                        f"its package {pkg} (priority {pr}) is neither in deploy/install-deps.sh's list nor in minbase")
        return None

    report = []
    for prog in sorted(uses.programs):
        use = where(prog, uses.programs)
        base = os.path.basename(prog)
        if base in EXEMPT or prog in EXEMPT:
            report.append((prog, f"exempt: {EXEMPT.get(prog, EXEMPT.get(base))}"))
            continue
        if prog in guards:
            if found[prog]:
                report.append((prog, f"any installed will do ({found[prog]}), else {' '.join(guards[prog])}"))
            else:
                failures.append(f"program {prog}, used at {use}: not installed (deploy/install-deps.sh installs "
                                f"{' '.join(guards[prog])}: run it)")
            continue
        if base in DEBIAN_PROVIDERS:
            pkg = DEBIAN_PROVIDERS[base]
            if not found[prog]:
                failures.append(f"program {prog}, used at {use}: not installed (Debian's package: {pkg}; run deploy/install-deps.sh)")
            elif pkg in listed or any(pkg in g for g in guards.values()):
                report.append((prog, f"Debian's {pkg} (listed){'' if owner.get(prog) == pkg else ' [here from ' + str(owner.get(prog)) + ']'}"))
            else:
                failures.append(f"program {prog}, used at {use}: Debian 12 ships it in {pkg}, which is not in "
                                f"deploy/install-deps.sh's list (here it comes from {owner.get(prog) or found[prog]})")
            continue
        if not found[prog]:
            failures.append(f"program {prog}, used at {use}: not installed, and no package of deploy/install-deps.sh's "
                            f"list provides it (add its Debian package to the list and run install-deps)")
            continue
        pkg = owner.get(prog)
        if pkg is None:
            failures.append(f"program {prog}, used at {use}: {found[prog]} belongs to no Debian package (dpkg -S): "
                            f"a fresh machine will not have it; add its package to deploy/install-deps.sh")
            continue
        ok = judge(prog, pkg, "program")
        if ok and pkg in foreign:
            failures.append(f"program {prog}, used at {use}: its package {pkg} here is not Debian's build "
                            f"(maintainer {foreign[pkg]}), so Debian's {pkg} may lack it: add {base} to "
                            f"DEBIAN_PROVIDERS in {os.path.relpath(__file__, root)} with the Debian package that ships it")
        elif ok:
            report.append((prog, ok))

    for mod in sorted(uses.modules):
        use = where(mod, uses.modules)
        if not module_files[mod]:
            failures.append(f"python module {mod}, imported at {use}: {sys.executable} cannot import it "
                            f"(add its python3-* package to deploy/install-deps.sh)")
            continue
        pkg = owner.get("py:" + mod)
        if pkg is None:
            failures.append(f"python module {mod}, imported at {use}: {module_files[mod]} belongs to no Debian package "
                            f"(pip?): add its python3-* package to deploy/install-deps.sh")
            continue
        ok = judge(mod, pkg, "python module")
        if ok:
            report.append((f"python3 module {mod}", ok))

    # npm: every package the browser test loads is a dependency of its package.json, installed at the locked version.
    for name in sorted(uses.npm):
        f = uses.npm[name][0][0]
        d = os.path.dirname(os.path.join(root, f))
        use = where(name, uses.npm)
        try:
            deps = json.load(open(os.path.join(d, "package.json"))).get("dependencies", {})
            lock = json.load(open(os.path.join(d, "package-lock.json")))["packages"].get(f"node_modules/{name}", {})
        except (OSError, ValueError, KeyError) as e:
            failures.append(f"npm package {name}, loaded at {use}: {e}")
            continue
        if name not in deps:
            failures.append(f"npm package {name}, loaded at {use}: not a dependency in {os.path.relpath(d, root)}/package.json")
            continue
        try:
            have = json.load(open(os.path.join(d, "node_modules", name, "package.json")))["version"]
        except (OSError, ValueError, KeyError):
            have = None
        if have is None or have != lock.get("version"):
            failures.append(f"npm package {name}, loaded at {use}: {'not installed' if have is None else 'version ' + have} in "
                            f"{os.path.relpath(d, root)}/node_modules, package-lock.json pins {lock.get('version')} "
                            f"(deploy/install-deps.sh runs npm ci there)")
        else:
            report.append((f"npm {name}", f"{have} in {os.path.relpath(d, root)}/node_modules (package-lock.json)"))

    # install-deps ran: every package of its list is installed.
    absent = [p for p in packages if p not in info]
    if absent:
        failures.append(f"not installed though deploy/install-deps.sh lists them: {' '.join(absent)} (run deploy/install-deps.sh)")

    width = max((len(r[0]) for r in report), default=10)
    for name, why in report:
        print(f"ok   {name:<{width}}  {why}")
        if verbose:
            table = uses.npm if name.startswith("npm ") else uses.modules if name.startswith("python3 module ") else uses.programs
            for f, n, how in table.get(name.split()[-1], []):
                print(f"       {f}:{n} ({how})")
    for f in failures:
        print(f"FAIL {f}")
    print(f"external programs: {len(uses.programs)} programs, {len(uses.modules)} python modules, {len(uses.npm)} npm "
          f"packages used; {len(failures)} failure{'' if len(failures) == 1 else 's'}; install-deps lists {len(packages)} "
          f"packages (+ guarded: {', '.join(k + ' -> ' + ' '.join(v) for k, v in guards.items()) or 'none'})")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
