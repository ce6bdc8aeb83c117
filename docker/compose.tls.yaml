# Adds Caddy as the HTTPS front of the service (see Caddyfile); use with compose.yaml:
#   SPINRATE_HOST=spin.example.org \
#     docker compose -f docker/compose.yaml -f docker/compose.tls.yaml up --build
services:
  spinrate:
    # Reached only through Caddy.
    ports: !reset []
  caddy:
    image: caddy:2
    ports:
      - "80:80"
      - "443:443"
    environment:
      SPINRATE_HOST: ${SPINRATE_HOST:-localhost}
    volumes:
      - ./Caddyfile:/etc/caddy/Caddyfile:ro
      - caddy-data:/data
    depends_on:
      - spinrate
    restart: unless-stopped

volumes:
  caddy-data:
