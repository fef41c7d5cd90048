services:
  don-server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:50051:50051"
    volumes:
      - don-data:/data
volumes:
  don-data:
