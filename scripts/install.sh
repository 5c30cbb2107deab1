#!/usr/bin/env bash
#! Installs gvf-safetyd and gvf-tools with the shipped models, the example configs, a config and
#! the systemd unit under a prefix (docs/operators.md, "Install"). Idempotent; an existing config
#! is never overwritten (the new one goes beside it as .new).
set -euo pipefail

usage() {
    cat <<'EOF'
usage: scripts/install.sh [--bin-from DIR] [--onnxruntime LIB] [--sysconfdir DIR] [PREFIX]

  PREFIX            install prefix (default /usr/local)
  --bin-from DIR    take gvf-safetyd and gvf-tools from DIR (e.g. target/release) instead of
                    running `cargo build --release`
  --onnxruntime LIB copy this ONNX Runtime library (libonnxruntime.so*) to PREFIX/lib/gvf-safety/
                    and name it in the installed config (default: not installed; the daemon then
                    uses ORT_DYLIB_PATH or the system's libonnxruntime.so)
  --sysconfdir DIR  config directory (default /etc/gvf-safety for PREFIX /usr or /usr/...,
                    else PREFIX/etc/gvf-safety)
  DESTDIR=DIR       (environment) stage everything under DIR; the installed files name the
                    paths without DIR
EOF
}

die() {
    echo "install.sh: $*" >&2
    exit 2
}

bin_from="" ort_lib="" etc_dir="" prefix=""
while [ $# -gt 0 ]; do
    case "$1" in
    --bin-from) bin_from=${2:?--bin-from needs a directory}; shift 2 ;;
    --onnxruntime) ort_lib=${2:?--onnxruntime needs a library path}; shift 2 ;;
    --sysconfdir) etc_dir=${2:?--sysconfdir needs a directory}; shift 2 ;;
    -h | --help) usage; exit 0 ;;
    -*) usage >&2; die "unknown option $1" ;;
    *) [ -z "$prefix" ] || die "more than one PREFIX given"; prefix=$1; shift ;;
    esac
done
prefix=${prefix:-/usr/local}
prefix=${prefix%/}
destdir=${DESTDIR:-}
destdir=${destdir%/}

root=$(cd "$(dirname "$0")/.." && pwd)
case "$prefix" in
/*) ;;
*) die "PREFIX must be an absolute path, got '$prefix'" ;;
esac
if [ -z "$etc_dir" ]; then
    case "$prefix" in
    /usr | /usr/*) etc_dir=/etc/gvf-safety ;;
    *) etc_dir=$prefix/etc/gvf-safety ;;
    esac
fi
etc_dir=${etc_dir%/}
# These paths are written into TOML strings and sed replacements.
for p in "$prefix" "$etc_dir"; do
    case "$p" in
    /*) ;;
    *) die "'$p' must be an absolute path" ;;
    esac
    case "$p" in
    *[\"\\\#\&\|]* | *$'\n'*) die "'$p' contains a character this script does not quote (\" \\ # & | newline)" ;;
    esac
done

bin_dir=$prefix/bin
share_dir=$prefix/share/gvf-safety
doc_dir=$prefix/share/doc/gvf-safety
lib_dir=$prefix/lib/gvf-safety
unit_dir=$prefix/lib/systemd/system

# 1. The binaries.
if [ -z "$bin_from" ]; then
    echo "building release binaries (cargo build --release)"
    (cd "$root" && cargo build --release --locked -p gvf_safetyd --bin gvf-safetyd -p gvf-tools --bin gvf-tools)
    bin_from=${CARGO_TARGET_DIR:-$root/target}/release
fi
for b in gvf-safetyd gvf-tools; do
    [ -x "$bin_from/$b" ] || die "$bin_from/$b is missing (build it with cargo build --release, or omit --bin-from)"
done
install -d "$destdir$bin_dir"
for b in gvf-safetyd gvf-tools; do
    install -m 0755 "$bin_from/$b" "$destdir$bin_dir/$b"
done

# 2. Models (ONNX files, cards, their training records in README.md), examples, docs.
install -d "$destdir$share_dir/models" "$destdir$share_dir/examples" "$destdir$doc_dir"
install -m 0644 "$root"/models/*.onnx "$root"/models/*.card.json "$root"/models/README.md \
    "$destdir$share_dir/models/"
install -m 0644 "$root"/config/examples/*.toml "$destdir$share_dir/examples/"
install -m 0644 "$root"/config/gvf-safetyd.toml "$destdir$share_dir/gvf-safetyd.toml"
install -m 0644 "$root"/docs/operators.md "$destdir$doc_dir/operators.md"

# 3. ONNX Runtime, if given.
ort_installed=""
if [ -n "$ort_lib" ]; then
    [ -f "$ort_lib" ] || die "--onnxruntime $ort_lib does not exist"
    install -d "$destdir$lib_dir"
    ort_installed=$lib_dir/$(basename "$ort_lib")
    install -m 0644 "$ort_lib" "$destdir$ort_installed"
fi

# 4. The config: the shipped one with absolute model paths (and the library, if installed).
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
{
    echo "# gvf-safetyd configuration, written by scripts/install.sh for $prefix: the full built-in"
    echo "# default with the installed models. Every key is optional; unknown keys are errors."
    echo "# Relative paths are relative to this file. See $doc_dir/operators.md."
    # Drop the source tree's header (its leading comment block).
    sed '1,/^$/{/^#/d}' "$root/config/gvf-safetyd.toml" |
        sed -e "s#^\(front_card\|rear_card\|speed_card\) = \"\.\./models/#\1 = \"$share_dir/models/#" \
            -e "s#^onnxruntime_library = \"\"#onnxruntime_library = \"$ort_installed\"#"
} >"$tmp/gvf-safetyd.toml"
grep -q '"\.\./' "$tmp/gvf-safetyd.toml" && die "config/gvf-safetyd.toml has a relative path this script does not rewrite"
install -d "$destdir$etc_dir"
config=$destdir$etc_dir/gvf-safetyd.toml
if [ ! -e "$config" ]; then
    install -m 0644 "$tmp/gvf-safetyd.toml" "$config"
    config_note="installed $etc_dir/gvf-safetyd.toml"
elif cmp -s "$tmp/gvf-safetyd.toml" "$config"; then
    config_note="$etc_dir/gvf-safetyd.toml is up to date"
else
    install -m 0644 "$tmp/gvf-safetyd.toml" "$config.new"
    config_note="kept your $etc_dir/gvf-safetyd.toml; the new default is beside it as gvf-safetyd.toml.new (diff them)"
fi

# 5. The systemd unit with this install's paths.
sed -e '2,4d' \
    -e "1a # Written by scripts/install.sh for $prefix from daemon/safetyd/gvf-safetyd.service." \
    -e "s#^Documentation=file:///usr/local/share/doc/gvf-safety/#Documentation=file://$doc_dir/#" \
    -e "s#^ExecStart=/usr/local/bin/gvf-safetyd run --config /etc/gvf-safety/#ExecStart=$bin_dir/gvf-safetyd run --config $etc_dir/#" \
    "$root/daemon/safetyd/gvf-safetyd.service" >"$tmp/gvf-safetyd.service"
grep -q "^ExecStart=$bin_dir/gvf-safetyd run --config $etc_dir/gvf-safetyd.toml\$" "$tmp/gvf-safetyd.service" ||
    die "daemon/safetyd/gvf-safetyd.service has an ExecStart this script does not rewrite"
install -d "$destdir$unit_dir"
install -m 0644 "$tmp/gvf-safetyd.service" "$destdir$unit_dir/gvf-safetyd.service"

echo "installed under ${destdir}${prefix}:"
echo "  $bin_dir/gvf-safetyd, $bin_dir/gvf-tools"
echo "  $share_dir/models/ (models), $share_dir/examples/ (example configs)"
echo "  $unit_dir/gvf-safetyd.service"
[ -z "$ort_installed" ] || echo "  $ort_installed (ONNX Runtime, named in the config)"
echo "config: $config_note"
if [ -z "$ort_installed" ]; then
    echo "ONNX Runtime: not installed; the daemon uses ORT_DYLIB_PATH or libonnxruntime.so on the system loader path (or rerun with --onnxruntime LIB)"
fi
