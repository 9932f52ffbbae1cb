#!/usr/bin/env python3
"""The house rule "no two files importing each other", checked: every pair of files of one crate
that import each other, by their `use` trees and inline `crate::`/`super::`/`self::` paths (comments
left out, test modules included), a `pub use` re-export followed one level to the file that defines
the item, and a parent's `mod child;` declarations counted as the parent's use of the child.

Usage: python3 scripts/mutual_imports.py [REPO_ROOT]   (default: this script's repository)
Prints one line a pair (TEST-ONLY where only test code makes one of its two directions) and exits
1, or exits 0 silently when there is none. It reads the files as text: a `use` inside a string,
or a path through a macro, can fool it."""
import os, re, sys
from collections import defaultdict

ROOT = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(os.path.abspath(__file__)), '..')


def crates():
    for dirpath, dirs, files in os.walk(ROOT):
        dirs[:] = sorted(d for d in dirs if d not in ('target', '.git', 'node_modules'))
        if 'Cargo.toml' in files and os.path.isdir(os.path.join(dirpath, 'src')):
            yield dirpath


def modpath(src, f):
    rel = os.path.relpath(f, src)[:-3].split(os.sep)
    if rel in (['lib'], ['main']):
        return ()
    if rel[-1] == 'mod':
        rel = rel[:-1]
    return tuple(rel)


def strip_comments(text):
    text = re.sub(r'/\*.*?\*/', lambda m: re.sub(r'[^\n]', ' ', m.group(0)), text, flags=re.S)
    return '\n'.join(re.sub(r'//.*', '', l) for l in text.split('\n'))


def split_top(s):
    out, depth, cur = [], 0, ''
    for ch in s:
        depth += (ch == '{') - (ch == '}')
        if ch == ',' and depth == 0:
            out.append(cur)
            cur = ''
        else:
            cur += ch
    out.append(cur)
    return [x.strip() for x in out if x.strip()]


def expand(tree):
    """`a::{b, c::{d, e}}` -> ['a::b', 'a::c::d', 'a::c::e']"""
    res = []
    for part in split_top(tree.strip()):
        j = part.find('{')
        if j < 0:
            res.append(part)
        else:
            for sub in expand(part[j + 1:part.rindex('}')]):
                res.append(part[:j] + sub)
    return res


def block_end(text, k):
    depth = 0
    for q in range(k, len(text)):
        if text[q] == '{':
            depth += 1
        elif text[q] == '}':
            depth -= 1
            if depth == 0:
                return q
    return len(text) - 1


USE = re.compile(r'(?<![\w:])((?:pub(?:\([^)]*\))?\s+)?)use\s+([^;]+);')
INLINE = re.compile(r'(?<![:\w])((?:crate|super|self)(?:::\w+)+)')
MOD = re.compile(r'^[ \t]*((?:#\[[^\]]*\]\s*)*)(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*;', re.M)


def analyse(crate):
    src = os.path.join(crate, 'src')
    files = {}
    for dp, ds, fs in os.walk(src):
        for f in fs:
            if f.endswith('.rs'):
                p = os.path.join(dp, f)
                files[modpath(src, p)] = p
    parsed = {}
    for mp, path in files.items():
        text = strip_comments(open(path, encoding='utf-8').read())
        test = [False] * (len(text) + 1)
        for m in re.finditer(r'#\[cfg\(test\)\]', text):
            k, semi = text.find('{', m.end()), text.find(';', m.end())
            end = semi if semi != -1 and (k == -1 or semi < k) else block_end(text, k)
            for q in range(m.start(), end + 1):
                test[q] = True
        inline = [(m.end() - 1, block_end(text, m.end() - 1))
                  for m in re.finditer(r'\bmod\s+\w+\s*\{', text)]
        parsed[mp] = (text, test, inline)

    def resolve(mp, p, pos):
        inline = parsed[mp][2]
        parts = [x.split(' as ')[0].strip() for x in p.split('::')]
        if parts[0] == 'crate':
            cur, parts = [], parts[1:]
        elif parts[0] in ('super', 'self'):
            cur = list(mp)
            nested = sum(1 for a, b in inline if a < pos < b)
            while parts and parts[0] in ('super', 'self'):
                if parts[0] == 'super':
                    if nested:
                        nested -= 1
                    else:
                        cur = cur[:-1]
                parts = parts[1:]
            if nested:
                return None  # a path inside the file's own inline module
        elif mp + (parts[0],) in files:
            cur = list(mp)  # a child module named relatively (`use child::Item`)
        else:
            return None
        full = cur + parts
        for k in range(len(full), -1, -1):
            if tuple(full[:k]) in files:
                return tuple(full[:k]), full[k:]
        return None

    reexports = defaultdict(dict)
    for mp, (text, test, inline) in parsed.items():
        for m in USE.finditer(text):
            if not m.group(1):
                continue
            for p in expand(m.group(2)):
                r = resolve(mp, p, m.start())
                if r and r[0] != mp:
                    name = p.split(' as ')[-1].split('::')[-1].strip()
                    reexports[mp][name] = r[0]

    edges = defaultdict(lambda: defaultdict(set))

    def add(a, r, kind):
        t, rest = r
        if t != a:
            edges[a][t].add(kind)
        if rest and rest[0] in reexports.get(t, {}) and reexports[t][rest[0]] != a:
            edges[a][reexports[t][rest[0]]].add(kind)

    for mp, (text, test, inline) in parsed.items():
        kind = lambda pos: 'test' if test[pos] else 'code'
        spans = []
        for m in USE.finditer(text):
            spans.append((m.start(), m.end()))
            for p in expand(m.group(2)):
                r = resolve(mp, p, m.start())
                if r:
                    add(mp, r, kind(m.start()))
        for m in INLINE.finditer(text):
            if any(a <= m.start() < b for a, b in spans):
                continue
            r = resolve(mp, m.group(1), m.start())
            if r:
                add(mp, r, kind(m.start()))
        for m in MOD.finditer(text):
            child = mp + (m.group(2),)
            if child in files:
                t = 'test' if test[m.start()] or 'cfg(test)' in m.group(1) else 'code'
                edges[mp][child].add(t)
    return files, edges


found = 0
for crate in crates():
    files, edges = analyse(crate)
    seen = set()
    for a in sorted(edges):
        for b in sorted(edges[a]):
            if a in edges.get(b, {}) and (b, a) not in seen:
                seen.add((a, b))
                ka, kb = edges[a][b], edges[b][a]
                tag = 'code' if 'code' in ka and 'code' in kb else 'TEST-ONLY'
                rel = lambda m: os.path.relpath(files[m], ROOT)
                print(f'{tag:9} {rel(a)} [{",".join(sorted(ka))}] <-> '
                      f'{rel(b)} [{",".join(sorted(kb))}]')
                found += 1
sys.exit(1 if found else 0)
