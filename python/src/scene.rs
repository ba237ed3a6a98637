//! `Scene`: a checked scene, changed key by key as `--set` changes it.

use balloon::scene::{parse_value, Scene, SceneError};
use pyo3::exceptions::{PyKeyError, PyOSError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::path::PathBuf;

/// A scene: every key of a scene file, each value checked.
#[pyclass(name = "Scene", module = "balloon._balloon")]
#[derive(Clone)]
pub struct PyScene {
    pub scene: Scene,
}

impl PyScene {
    /// A file that cannot be read is `OSError`; every other refusal is bad input.
    fn checked(scene: Result<Scene, SceneError>) -> PyResult<Self> {
        scene.map(|scene| Self { scene }).map_err(|e| match e {
            SceneError::Io { .. } => PyOSError::new_err(crate::message(&e)),
            other => crate::value_error(&other),
        })
    }
}

#[pymethods]
impl PyScene {
    /// The scene file at `path`.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Self::checked(Scene::load(&path, &[]))
    }

    /// The built-in default scene (`balloon simulate` without `--scene`).
    #[staticmethod]
    fn default() -> PyResult<Self> {
        Self::checked(Scene::builtin(&[]))
    }

    /// A scene from TOML text; `origin` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (text, origin = "scene"))]
    fn from_toml(text: &str, origin: &str) -> PyResult<Self> {
        Self::checked(Scene::from_toml(text, origin, &[]))
    }

    /// Set `key` (a dotted path such as `passive.g`) to `value`, checked as
    /// `--set key=value` is, with its message on a `ValueError`. The scene is
    /// unchanged if the new value is refused.
    fn set(&mut self, key: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let values = PyDict::new(value.py());
        values.set_item(key, value)?;
        self.update(&values)
    }

    /// Set every `key: value` of `values` at once, as several `--set`s are
    /// applied: in order, the scene checked once they are all in (so that
    /// `run.duration` and `metrics.steady_periods` can change together).
    fn update(&mut self, values: &Bound<'_, PyDict>) -> PyResult<()> {
        let args = values
            .iter()
            .map(|(key, value)| Ok(format!("{}={}", key.extract::<String>()?, literal(&value)?)))
            .collect::<PyResult<Vec<_>>>()?;
        let text = self.to_toml()?;
        self.scene = Self::checked(Scene::from_toml(&text, "scene", &args))?.scene;
        Ok(())
    }

    /// The value at `key` (a section is a dict); `KeyError` if the scene has none.
    fn get(&self, py: Python<'_>, key: &str) -> PyResult<Py<PyAny>> {
        let table = self.scene.to_table().map_err(|e| crate::value_error(&e))?;
        let mut parts = key.split('.');
        let first = parts.next().unwrap_or(key);
        let mut value = table.get(first);
        for part in parts {
            value = value.and_then(|v| v.as_table()).and_then(|t| t.get(part));
        }
        let value = value.ok_or_else(|| PyKeyError::new_err(format!("no key `{key}` in the scene")))?;
        to_python(py, value)
    }

    fn __getitem__(&self, py: Python<'_>, key: &str) -> PyResult<Py<PyAny>> {
        self.get(py, key)
    }

    fn __setitem__(&mut self, key: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        self.set(key, value)
    }

    /// The scene as a TOML file, every key spelled out (what
    /// `balloon scene` prints, and what `Scene.from_toml` reads back).
    fn to_toml(&self) -> PyResult<String> {
        toml::to_string(&self.scene).map_err(|e| crate::value_error(&e))
    }

    /// An independent copy.
    fn copy(&self) -> Self {
        self.clone()
    }

    fn __copy__(&self) -> Self {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }

    /// Pickled as its TOML (for multiprocessing and joblib).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let from_toml = slf.get_type().getattr("from_toml")?;
        Ok((from_toml, (slf.borrow().to_toml()?,)))
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<PyScene>()
            .is_ok_and(|other| other.borrow().scene == self.scene)
    }

    fn __repr__(&self) -> String {
        let s = &self.scene;
        format!(
            "Scene(control.kind={}, passive.g={}, run.duration={}, plant.driver={})",
            s.control.kind.name(),
            s.passive.g,
            s.run.duration,
            s.plant.driver.name()
        )
    }
}

/// `value` as `--set` would be given it on the command line: a number,
/// boolean or array as its TOML literal, a string as is (quoted only where
/// `--set` would otherwise read it as another type, so `"3"` stays a string).
fn literal(value: &Bound<'_, PyAny>) -> PyResult<String> {
    let toml = toml_value(value)?;
    Ok(match &toml {
        toml::Value::String(s) if matches!(parse_value(s), toml::Value::String(_)) => s.clone(),
        other => other.to_string(),
    })
}

/// A Python value as a TOML value: bool, int, float, str, or a list or
/// tuple of them.
fn toml_value(value: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if value.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(value.extract()?));
    }
    if value.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(value.extract()?));
    }
    if value.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(value.extract()?));
    }
    if value.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(value.extract()?));
    }
    if value.is_instance_of::<PyList>() || value.is_instance_of::<PyTuple>() {
        let items = value
            .try_iter()?
            .map(|item| toml_value(&item?))
            .collect::<PyResult<_>>()?;
        return Ok(toml::Value::Array(items));
    }
    // NumPy's scalars: an integer has __index__, a float has __float__.
    if value.hasattr("__index__")? {
        return Ok(toml::Value::Integer(value.call_method0("__index__")?.extract()?));
    }
    if value.hasattr("__float__")? {
        return Ok(toml::Value::Float(value.call_method0("__float__")?.extract()?));
    }
    Err(PyTypeError::new_err(format!(
        "{}: a scene value is a number, a boolean, a string or a list of them",
        value.repr()?
    )))
}

fn to_python(py: Python<'_>, value: &toml::Value) -> PyResult<Py<PyAny>> {
    Ok(match value {
        toml::Value::String(s) => s.into_pyobject(py)?.into_any().unbind(),
        toml::Value::Integer(i) => (*i).into_pyobject(py)?.into_any().unbind(),
        toml::Value::Float(f) => (*f).into_pyobject(py)?.into_any().unbind(),
        toml::Value::Boolean(b) => (*b).into_pyobject(py)?.to_owned().into_any().unbind(),
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any().unbind(),
        toml::Value::Array(items) => {
            let items = items.iter().map(|v| to_python(py, v)).collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any().unbind()
        }
        toml::Value::Table(table) => {
            let dict = PyDict::new(py);
            for (k, v) in table {
                dict.set_item(k, to_python(py, v)?)?;
            }
            dict.into_any().unbind()
        }
    })
}
