# Qball-X4 ground control station on the embedded simulator.
# Ports: 8000 the console and REST API (qball serve), 8080 the viser 3D view.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY sim ./sim
COPY backend ./backend
COPY configs ./configs
COPY frontend ./frontend
RUN pip install --no-cache-dir -e .  # editable: the configs/ folder is read from the source tree
EXPOSE 8000 8080
# the console on the embedded simulator; the operator token is printed once at start
# (or set one: docker run -e QBALL_TOKEN=...); recordings are kept in /app/runs/server
VOLUME /app/runs
CMD ["qball", "serve", "--host", "0.0.0.0", "--port", "8000", "--viser-port", "8080"]
