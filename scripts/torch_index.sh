# Sourced by scripts/setup.sh and scripts/wheelhouse.sh: where torch's CPU build comes from.
# PyPI's torch==2.13.0 is the CUDA build (about 3 GB of nvidia-* wheels and triton); PyTorch's own CPU
# index serves 2.13.0+cpu (about 200 MB), which pip prefers as the higher version once that index is
# added. BCI_PIP_ARGS (the user's own pip arguments) or BCI_TORCH_INDEX="" leave the choice to pip's
# configuration.
# bci_torch_args PYTHON sets TORCH_ARGS (pip arguments) and torch_why (one line saying why).
bci_torch_args() {
  local python="$1" index="${BCI_TORCH_INDEX-https://download.pytorch.org/whl/cpu}"
  TORCH_ARGS=()
  if [ -n "${BCI_PIP_ARGS:-}" ]; then
    torch_why="BCI_PIP_ARGS is set, so pip's own choice"
  elif [ -z "$index" ]; then
    torch_why="BCI_TORCH_INDEX is empty, so pip's own choice"
  elif "$python" - "$index" >/dev/null 2>&1 <<'PY'
import os, sys, urllib.parse, urllib.request
url = sys.argv[1].rstrip("/")
if url.startswith("file://"):   # a local copy of the index (PEP 503 folders)
    sys.exit(0 if os.path.isdir(os.path.join(urllib.parse.urlparse(url).path, "torch")) else 1)
urllib.request.urlopen(url + "/torch/", timeout=8)
PY
  then
    TORCH_ARGS=(--extra-index-url "$index"); torch_why="from PyTorch's CPU index $index"
  else
    torch_why="$index is not reachable, so what pip's configuration gives"
  fi
}
