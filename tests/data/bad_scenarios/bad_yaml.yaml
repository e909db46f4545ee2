# expect: not valid YAML
name: broken
grid: {size: 20, cell_m: 100
clusters: [
