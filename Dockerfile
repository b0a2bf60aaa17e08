# Qball-X4 ground control station on the embedded simulator.
# Ports: 8000 the console and REST API (qball serve), 8080 the viser 3D view.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY sim ./sim
COPY backend ./backend
COPY configs ./configs
RUN pip install --no-cache-dir -e .  # editable: the configs/ folder is read from the source tree
EXPOSE 8000 8080
# until the server lands (issue 6) the image runs the thesis' scenario 1 and keeps its output
CMD ["qball", "sim", "scenario1", "--out", "/app/runs/scenario1"]
